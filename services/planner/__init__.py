"""The planner: kinematics, closed-form IK, sphere geometry, cost terms, the batched particle
optimiser, the sequential baseline and the final fcl check (the pure core), and the bus service
(``python -m services.planner``, see ``service.py``).

    from services.planner import plan
    reply = plan(request)   # schemas.planner.PlanReply, or schemas.base.Error naming the cause
"""

from services.planner.ik import ik_all
from services.planner.kinematics import ArmKinematics
from services.planner.planner import plan
from services.planner.sequential import plan_sequential

__all__ = ["ArmKinematics", "ik_all", "plan", "plan_sequential"]
