"""Names of the agent's behaviour switches, shared by the JAX agent, the training config and the robot runtime."""

GOAL_POINTS = ("centre", "frontier")  # a goal cell drives to its centre (the paper) or its nearest frontier
# How frontier cells are ranked by path length from the robot (the goal teacher, the 'frontier' goal point): those
# nearer than a minimum pay NEAR_PENALTY_M, so they are chosen only when no farther one is reachable.
NEAR_PENALTY_M = 1e3
FRONTIER_POINT_MIN_M = 1.0  # the 'frontier' goal point's minimum
# How long a long-term goal is held: `local_steps` steps ('period', the paper), or until the robot arrives within
# GOAL_ARRIVAL_M of it or its goal cell holds no frontier any more, at most `local_steps` ('arrival').
GOAL_UNTIL = ("period", "arrival")
GOAL_ARRIVAL_M = 0.5
GOAL_MASKS = ("frontier", "none")  # long-term goals: frontier cells of the agent's map, or any cell
# Network compute precision (TrainConfig.precision): "auto" is bfloat16 on a GPU/TPU, float32 on the CPU.
PRECISIONS = ("auto", "float32", "bfloat16")
