"""Training of the language module's models (``python -m training.lora``): reads bench/llm_data/, writes
adapters that services/llm/ loads; the service never imports it (tests/test_import_cycles.py checks it)."""
