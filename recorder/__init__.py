"""The bus recorder: ``python -m recorder {record,info,cat,play,recover}`` (see ``recorder.__main__``).

Recordings are MCAP files with one channel per Zenoh key (and encoding), payloads written
verbatim, schemas from ``schemas``; see ``recorder.channels`` for the channel layout.
"""

from recorder.errors import RecorderError
from recorder.info import FileInfo, file_info
from recorder.mcapio import McapSink, Recorded, Scan
from recorder.recover import recover

__all__ = ["FileInfo", "McapSink", "Recorded", "RecorderError", "Scan", "file_info", "recover"]
