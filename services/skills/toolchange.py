"""Tool changing at the rack: park the mounted tool in its slot, couple the new one, verify.

Each move to or from the rack is planned by the planner (``RackGoal``: dock = collision-free
approach plus a straight descent onto the slot; retreat = a straight ascent), executed with
monitoring, and every couple or release is confirmed by the sim's tool state before going on.
"""

from __future__ import annotations

from models import TOOL_NAMES
from schemas.planner import RackGoal
from services.skills.execution import run_checked
from services.skills.ports import Arm, Motion, fail


def _rack_move(arm: Arm, motion: Motion, tool_slot: str, action: str, mounted: str) -> None:
    """Plan and run a dock onto, or a retreat from, ``tool_slot``. The flange may touch the tool in
    that slot (a dock ends on it, a retreat after a release starts on it); nothing else."""
    world = motion.ground()
    plan = motion.plan(world, RackGoal(tool=tool_slot, action=action), mounted, arm.joints())  # type: ignore[arg-type]
    run_checked(arm, plan.points, f"{action} at the {tool_slot} slot", allowed=(f"tool_{tool_slot}",))


def change_tool(arm: Arm, motion: Motion, tool: str) -> list[str]:
    """Mount ``tool``; returns the steps taken (``release two_finger``, ``couple suction``).

    Raises SkillError naming the tool when the rack or the coupling does not confirm.
    """
    if tool not in TOOL_NAMES:
        raise fail("invalid_request", f"unknown tool {tool!r}; tools: {', '.join(TOOL_NAMES)}")
    state = arm.tool_state()
    if state.held_object is not None:
        raise fail("invalid_request", f"cannot change tools while holding {state.held_object}",
                   object_id=state.held_object)
    done: list[str] = []
    current = state.mounted
    if current == tool:
        return done
    if current is not None:
        _rack_move(arm, motion, current, "dock", current)
        after = arm.release(current)
        if after.mounted is not None:
            raise fail("execution_failed", f"the rack did not take {current}: {after.mounted} is still mounted")
        done.append(f"release {current}")
        _rack_move(arm, motion, current, "retreat", "")
    _rack_move(arm, motion, tool, "dock", "")
    after = arm.couple(tool)
    if after.mounted != tool:
        raise fail("execution_failed", f"coupling {tool} failed: the sim reports {after.mounted or 'a bare flange'}")
    done.append(f"couple {tool}")
    _rack_move(arm, motion, tool, "retreat", tool)
    if arm.tool_state().mounted != tool:
        raise fail("execution_failed", f"{tool} came off while leaving the rack")
    return done
