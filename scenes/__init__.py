"""Scene authoring: sample apartments as pure data, compile them to standalone MJCF, validate scene files.

Modules: `spec` (frozen scene data), `catalogue` (furniture items), `layout` (rooms, doors, walls),
`placement` / `furnish` (putting furniture in rooms), `palette` / `textures` (materials and PNG textures),
`generate` (`sample_spec` and the CLI), `mjcf` (`to_mjcf`, `write_scene`), `preview` (top-down PNG),
`validate` (`validate_scene`, `SceneError` and the CLI). See docs/CONVENTIONS.md for the scene format.
"""
