"""autochem's processes. Each sub-package is one service; ``runtime`` is the bus layer they share.

``python -m services up`` starts the whole system from ``compose.yaml`` as local processes.
"""

import os

# The one place the rendering backend is chosen. MuJoCo picks its OpenGL platform when it is first
# imported (the sim's modules import it, and so do the planner's kinematics), so MUJOCO_GL must be set
# before that. Python runs this file before any module of the package: every service and every
# in-process run (services/executive/simrun.py) has it set in time, and so has a script or test
# outside the package (bench/, tests/) that imports a services module before it imports mujoco.
# Offscreen EGL unless the user chose otherwise.
os.environ.setdefault("MUJOCO_GL", "egl")
