"""Pure planning of the flip / flatten / pair (and relay) primitives from the daemon's perception (numpy only)."""

from primitives.plan import (ARMS, DEFAULT_WORKSPACE, GRIPPER_STATES, PLAN_SCHEMA, PRIMITIVES, Plan,
                             PlanError, ReachBox, Waypoint, Workspace, validate_plan)
from primitives.planners import plan_flatten, plan_flip, plan_pair, plan_relay, plan_smooth

__all__ = ["ARMS", "DEFAULT_WORKSPACE", "GRIPPER_STATES", "PLAN_SCHEMA", "PRIMITIVES", "Plan",
           "PlanError", "ReachBox", "Waypoint", "Workspace", "validate_plan", "plan_flatten",
           "plan_flip", "plan_pair", "plan_relay", "plan_smooth"]
