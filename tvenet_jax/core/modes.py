"""Names of the agent's behaviour switches, shared by the JAX agent, the training config and the robot runtime."""

GOAL_POINTS = ("centre", "frontier")  # a goal cell drives to its centre (the paper) or its nearest frontier
# How frontier cells are ranked by path length from the robot (the goal teacher, the 'frontier' goal point): those
# nearer than a minimum pay NEAR_PENALTY_M, so they are chosen only when no farther one is reachable.
NEAR_PENALTY_M = 1e3
FRONTIER_MIN_GOAL_M = 1.0  # the minimum of the 'frontier' goal point and the teachergoal diagnostic (as the
# training teacher's default imitation.global_min_goal_m)
# How long a long-term goal is held: `local_steps` steps ('period', the paper), or until the robot arrives within
# GOAL_ARRIVAL_M of it or its goal cell holds no frontier any more, at most `local_steps` ('arrival').
GOAL_UNTIL = ("period", "arrival")
GOAL_ARRIVAL_M = 0.5
GOAL_MASKS = ("frontier", "none")  # long-term goals: frontier cells of the agent's map, or any cell
# Network compute precision (TrainConfig.precision): "auto" is bfloat16 on a GPU/TPU, float32 on the CPU.
PRECISIONS = ("auto", "float32", "bfloat16")


def add_goal_rule_args(parser, default: str) -> None:
    """`--goal-point` / `--goal-until` on an argparse parser (train.evaluate, the robot's deploy CLI); `default`
    names where an unset flag's value comes from (e.g. "the checkpoint's")."""
    parser.add_argument("--goal-point", choices=GOAL_POINTS,
                        help="where a chosen goal cell sends the planner: its centre (the paper) or its frontier cell "
                             f"nearest by path (default: {default})")
    parser.add_argument("--goal-until", choices=GOAL_UNTIL,
                        help="how long a goal is held: the decision period (the paper), or until it is reached or its "
                             f"cell holds no frontier, at most the period (default: {default})")


def goal_rule_overrides(args) -> dict:
    """The AgentConfig fields `add_goal_rule_args`' flags set (those given)."""
    return {k: v for k, v in (("goal_point", args.goal_point), ("goal_until", args.goal_until)) if v is not None}
