"""The bus runtime every service uses: typed config, the typed Zenoh bus, logging, the service shell."""

from services.runtime.bus import Bus, BusUnavailable, Publisher, RpcError, ServiceError, new_request_id
from services.runtime.config import BusConfig, ConfigError
from services.runtime.service import ServiceContext, run_service

__all__ = [
    "Bus",
    "BusConfig",
    "BusUnavailable",
    "ConfigError",
    "Publisher",
    "RpcError",
    "ServiceContext",
    "ServiceError",
    "new_request_id",
    "run_service",
]
