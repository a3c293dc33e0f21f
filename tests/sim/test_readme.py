"""Every command in services/sim/README.md runs (in a subprocess, in a temporary folder)."""

import json
import pathlib
import re
import subprocess
import sys

import cv2
import msgspec
import numpy as np

from models import HERE
from schemas.calibration import CalibrationFile

ROOT = HERE.parent
README = ROOT / "services" / "sim" / "README.md"


def readme_commands() -> list[str]:
    blocks = re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S)
    return [line for b in blocks for line in b.splitlines() if line.strip()]


def test_readme_commands_run(tmp_path: pathlib.Path) -> None:
    cmds = readme_commands()
    assert len(cmds) == 2
    for cmd in cmds:
        # Outputs go to the temporary folder, not into the checkout.
        cmd = cmd.replace("docs/img", str(tmp_path / "img")).replace(
            "models/camera_calibration.json", str(tmp_path / "c.json")
        )
        cmd = cmd.replace("--out sim_bench.json", f"--out {tmp_path / 'bench.json'}")
        args = cmd.split()
        assert args[0] == "python"
        res = subprocess.run([sys.executable, *args[1:]], cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr[-2000:]
    # The committed picture is the default scene as rendered now (llvmpipe renders it byte-identically
    # here; allow a little slack for another Mesa build).
    fresh = cv2.imread(str(tmp_path / "img" / "cam1.png"))
    committed = cv2.imread(str(ROOT / "docs" / "img" / "cam1.png"))
    assert fresh is not None and committed is not None
    assert np.mean(np.abs(fresh.astype(float) - committed.astype(float))) < 1.0
    assert msgspec.json.decode((tmp_path / "c.json").read_bytes(), type=CalibrationFile).cameras[0].name == "cam1"
    summary = json.loads((tmp_path / "bench.json").read_text())["summary"]
    assert summary["n_seeds"] == 2 and summary["failures"] == 0
    # rates are the benchmark's figures (docs/benchmarks.md), not this test's: a busy machine slows them
    assert summary["steps_per_s"] > 0 and summary["render_ms_cam1"] > 0
    assert summary["service_runs"] == 2 and summary["service_failures"] == 0
    # The service at RTF=max is slower with its cameras on (renders) than with them off.
    assert 0 < summary["service_rtf_cameras_on"] < summary["service_rtf_cameras_off"]


def test_readme_service_command_is_the_one_the_service_test_runs() -> None:
    # The service runs until SIGTERM, so it is not run here: tests/sim/test_service.py starts
    # ``python -m services.sim`` with these variables over a loopback router.
    blocks = re.findall(r"```console\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks == ["AUTOCHEM_SIM_RTF=max AUTOCHEM_SIM_SEED=3 python -m services.sim\n"]
