"""Renderers: `render_view` picks the fast column ray caster (`fast.render_fast`, the default) or the reference
ray caster (`raycast.render`); both take the same arguments and return the same `RenderOut` pictures. A table with
mesh triangles (`SceneGeoms.mesh`) adds their pass (`mesh.render_with_meshes`) to either."""

from __future__ import annotations

import jax.numpy as jnp

from tvenet_jax.render.fast import OUTPUTS, render_fast
from tvenet_jax.render.mesh import render_with_meshes
from tvenet_jax.render.raycast import Lights, RenderOut, render
from tvenet_jax.sim.geoms import SceneGeoms

METHODS = ("fast", "reference")


def render_view(
    geoms: SceneGeoms,
    lights: Lights,
    cam_pos: jnp.ndarray,
    cam_rot: jnp.ndarray,
    hfov: jnp.ndarray,
    *,
    size: int,
    far: float = 10.0,
    chunk: int = 16,
    rgb_scale: jnp.ndarray | None = None,
    method: str = "fast",
    outputs: str = "rgb_depth_seg",
    rays: jnp.ndarray | None = None,
    kernel: str = "auto",
    shade_kernel: str = "auto",
) -> RenderOut:
    """Render one view (arguments as `raycast.render`). method "fast" (level camera, vertical extrusions: the
    scenes this project generates) or "reference" (any pose and geom rotation). outputs "rgb_depth_seg",
    "depth_seg" or "rgb_depth": fields not rendered are zeros (the reference always renders all three). rays:
    optional float[S, S, 3] body-frame ray table of a calibrated camera (`core.camera.sim_ray_table`) replacing
    the hfov pinhole; depth stays planar. kernel, shade_kernel: the fast ray caster's nearest-hit scan and shading
    (`fast.render_fast`)."""
    if method not in METHODS:
        raise ValueError(f"render method {method!r}; use one of {METHODS}")
    if outputs not in OUTPUTS:
        raise ValueError(f"render outputs {outputs!r}; use one of {OUTPUTS}")
    if geoms.mesh is not None:  # triangles: the primitives by `method`, then the triangle pass
        return render_with_meshes(geoms, lights, cam_pos, cam_rot, hfov, size=size, far=far, chunk=chunk,
                                  rgb_scale=rgb_scale, outputs=outputs, rays=rays, method=method, kernel=kernel,
                                  shade_kernel=shade_kernel)
    if method == "reference":
        out = render(
            geoms, lights, cam_pos, cam_rot, hfov, size=size, far=far, chunk=chunk, rgb_scale=rgb_scale, rays=rays
        )
        if outputs == "depth_seg":
            out = out.replace(rgb=jnp.zeros_like(out.rgb))
        elif outputs == "rgb_depth":
            out = out.replace(seg=jnp.zeros_like(out.seg))
        return out
    return render_fast(
        geoms,
        lights,
        cam_pos,
        cam_rot,
        hfov,
        size=size,
        far=far,
        chunk=chunk,
        rgb_scale=rgb_scale,
        outputs=outputs,
        rays=rays,
        kernel=kernel,
        shade_kernel=shade_kernel,
    )
