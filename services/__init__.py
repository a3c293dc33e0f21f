"""autochem's processes. Each sub-package is one service; ``runtime`` is the bus layer they share.

``python -m services up`` starts the whole system from ``compose.yaml`` as local processes.
"""

import os

# MuJoCo picks its OpenGL platform when it is first imported, and the planner's kinematics import it
# too: a process that renders (the sim, or an in-process run such as services/executive/simrun.py)
# must have this set before any of them is imported. Offscreen EGL unless the user chose otherwise.
os.environ.setdefault("MUJOCO_GL", "egl")
