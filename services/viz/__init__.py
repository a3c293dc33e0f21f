"""The lab as Foxglove messages: pure adapters (``adapters.py``) and their bus shell (``service.py``)."""
