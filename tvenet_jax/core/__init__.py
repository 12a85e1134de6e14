"""The jax-free bottom layer: rules that the simulator, the trainer and the robot runtime share (numpy-generic)."""
