"""On-robot runtime of an exported agent: torch, NumPy and OpenCV on top of the jax-free `tvenet_jax.core`.

`runtime.RobotAgent` (the agent loop), `settings` (the agent's config read from the export's manifest), `mapping` (NumPy
maps; the host A* is `core.astar`), `torch_modules` (the networks' torch mirrors, which load the exported `.pt`
state dicts), `engines` (TorchScript / state dict / ONNX Runtime), `hardware` (Jetbot camera, motors, safety stop),
`virtual` (the simulated Jetbot: imports the simulator, jax and mujoco, when one is built), `loop` (the timed robot
loop), `record` (trajectory, maps, pictures); `python -m tvenet_jax.deploy` runs it. Nothing here imports jax, flax
or mujoco at import time (tests/test_layers.py checks it).
"""
