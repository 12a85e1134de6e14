"""The jax-free bottom layer (standard library and numpy only) that the simulator, the trainer and the robot runtime
share: `frames` (poses, frames, map layout; array-generic), `grid` and `astar` (the planning grid and the one host A*),
`geoms` (geom type layout), `config` (the map, network, agent and training-section configs), `pose_rule`, `modes`,
`camera` (camera models and the runtime's crop) and `stats`. docs/CONVENTIONS.md ("Layers") gives the import rules.
"""
