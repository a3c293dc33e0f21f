"""Render the default scene from both cameras and write the camera calibration file.

    python -m services.sim.snapshot --img-dir docs/img --calibration models/camera_calibration.json

Writes ``<img-dir>/cam1.png``, ``<img-dir>/cam2.png`` and the calibration JSON that perception reads
(``services/sim/cameras.py`` documents its frames).
"""

from __future__ import annotations

import argparse
import pathlib

import cv2

from services.sim.lab import Lab


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--img-dir", type=pathlib.Path, required=True)
    ap.add_argument("--calibration", type=pathlib.Path, required=True)
    args = ap.parse_args(argv)
    lab = Lab()
    args.img_dir.mkdir(parents=True, exist_ok=True)
    for cam in lab.scene.cameras:
        path = args.img_dir / f"{cam}.png"
        if not cv2.imwrite(str(path), cv2.cvtColor(lab.render(cam), cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write {path}")
        print(path)
    lab.write_calibration(args.calibration)
    print(args.calibration)
    lab.close()


if __name__ == "__main__":
    main()
