"""Names of the agent's behaviour switches, shared by the JAX agent, the training config and the robot runtime."""

GOAL_MASKS = ("frontier", "none")  # long-term goals: frontier cells of the agent's map, or any cell
# Network compute precision (TrainConfig.precision): "auto" is bfloat16 on a GPU/TPU, float32 on the CPU.
PRECISIONS = ("auto", "float32", "bfloat16")
