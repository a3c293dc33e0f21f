"""The MuJoCo lab (pure core): ``Lab`` owns the model and data, steps deterministically and
exposes typed readers and commands; the bus shell comes separately.

    from services.sim import Lab
    lab = Lab()            # default scene; lab.reset(seed) for a random one
    lab.run_for(1.0)
    lab.scale_raw(), lab.render("cam1")
"""

from services.sim.base import LabConfig, SimError
from services.sim.lab import Lab

__all__ = ["Lab", "LabConfig", "SimError"]
