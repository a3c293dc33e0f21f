"""The sim service's typed config, parsed once from the environment (as compose sets it).

    AUTOCHEM_SIM_RTF          real-time factor: a number > 0 (1 = live, the default), or ``max``
                              (as fast as the CPU goes). Only the pacing sleeps depend on it.
    AUTOCHEM_SIM_SEED         the scene at start: an integer >= 0 draws a random scene from it;
                              unset or empty = the default scene
    AUTOCHEM_SIM_CAMERA_HZ    camera rate in sim time, 0..50 (default: the layout's 5 Hz); 0 = only
                              on request (``sim/rpc/capture``)
    AUTOCHEM_SIM_CALIBRATION  where to write the camera calibration file perception reads
                              (default ``models/camera_calibration.json``; rewritten only if it differs)
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Mapping
from dataclasses import dataclass

from models import HERE, load_layout
from services.runtime.config import ConfigError

ENVIRONMENT: tuple[tuple[str, str], ...] = (
    ("AUTOCHEM_SIM_RTF", "real-time factor: a number > 0 (default 1, live) or max"),
    ("AUTOCHEM_SIM_SEED", "an integer >= 0 draws a random scene at start (default: the default scene)"),
    ("AUTOCHEM_SIM_CAMERA_HZ", "camera rate in sim time, 0..50 (default: the layout's 5 Hz); 0: on request only"),
    ("AUTOCHEM_SIM_CALIBRATION", "where the camera calibration is written (default models/camera_calibration.json)"),
    ("MUJOCO_GL", "offscreen rendering backend (default egl; osmesa is the slower fallback)"),
)
"""The variables of the module docstring, for ``python -m services.sim --help``."""

MAX_RTF = 1000.0
MAX_CAMERA_HZ = 50.0
DEFAULT_CALIBRATION = HERE / "camera_calibration.json"


def default_camera_hz() -> float:
    rate = load_layout().cameras["rate_hz"]
    assert isinstance(rate, int | float)
    return float(rate)


@dataclass(frozen=True)
class SimConfig:
    """rtf: the real-time factor, sim s per wall s (1: live; None: as fast as it goes); seed: the
    random scene at start (None: the default scene); camera_hz: frames per second of sim time, the
    layout's 5 Hz by default (0: on request only); calibration: the camera calibration file to write,
    by default the one perception reads (``models/camera_calibration.json``)."""

    rtf: float | None = 1.0
    seed: int | None = None
    camera_hz: float = 5.0
    calibration: pathlib.Path = DEFAULT_CALIBRATION

    def __post_init__(self) -> None:
        if self.rtf is not None and not (math.isfinite(self.rtf) and 0 < self.rtf <= MAX_RTF):
            raise ConfigError(f"AUTOCHEM_SIM_RTF must be in (0, {MAX_RTF:g}] or 'max', got {self.rtf}")
        if self.seed is not None and self.seed < 0:
            raise ConfigError(f"AUTOCHEM_SIM_SEED must be an integer >= 0, got {self.seed}")
        if not (math.isfinite(self.camera_hz) and 0 <= self.camera_hz <= MAX_CAMERA_HZ):
            raise ConfigError(f"AUTOCHEM_SIM_CAMERA_HZ must be in [0, {MAX_CAMERA_HZ:g}], got {self.camera_hz}")
        if not self.calibration.parent.is_dir():
            raise ConfigError(f"AUTOCHEM_SIM_CALIBRATION={str(self.calibration)!r}: folder "
                              f"{str(self.calibration.parent)!r} does not exist")

    @classmethod
    def from_env(cls, env: Mapping[str, str]) -> SimConfig:
        """Parse the variables of the module docstring. Raises ConfigError naming the variable."""
        raw_rtf = env.get("AUTOCHEM_SIM_RTF", "1").strip()
        rtf: float | None = None if raw_rtf.lower() == "max" else _number("AUTOCHEM_SIM_RTF", raw_rtf, "a number or 'max'")
        raw_seed = env.get("AUTOCHEM_SIM_SEED", "").strip()
        seed: int | None = None
        if raw_seed:
            try:
                seed = int(raw_seed)
            except ValueError:
                raise ConfigError(f"AUTOCHEM_SIM_SEED={raw_seed!r} is not an integer") from None
        raw_hz = env.get("AUTOCHEM_SIM_CAMERA_HZ", "").strip()
        hz = _number("AUTOCHEM_SIM_CAMERA_HZ", raw_hz, "a number") if raw_hz else default_camera_hz()
        raw_cal = env.get("AUTOCHEM_SIM_CALIBRATION", "").strip()
        cal = pathlib.Path(raw_cal) if raw_cal else DEFAULT_CALIBRATION
        return cls(rtf=rtf, seed=seed, camera_hz=hz, calibration=cal)


def _number(name: str, raw: str, what: str) -> float:
    try:
        return float(raw)
    except ValueError:
        raise ConfigError(f"{name}={raw!r} is not {what}") from None
