"""On-robot runtime of an exported agent (imports only torch, NumPy and OpenCV; never jax).

`runtime.Agent` (the agent loop), `mapping` / `planner` (NumPy maps and host A*), `engines` (TorchScript /
ONNX Runtime), `hardware` (Jetbot camera, motors, safety stop), `virtual` (the simulated Jetbot), `loop`
(the timed robot loop), `record` (trajectory, maps, pictures); `python -m tvenet_jax.deploy` runs it.
"""
