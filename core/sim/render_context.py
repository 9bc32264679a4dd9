"""robosuite's hard reset, without re-uploading the scene to the GL context.

A hard reset (robosuite's default, and LIBERO's) rebuilds the MjSim from the task's XML and, with it, the
offscreen render context: every mesh and texture of the scene (1.0 M vertices and 147 MB of textures in
libero_object) is uploaded to OpenGL again, 2.7 s of a 3.9 s reset with software GL on a 2-core AMD EPYC.
The new model is built from the same asset files, so the old context can draw it: it is handed to the new
sim instead. The physics is robosuite's own hard reset (a soft reset would be 10x faster but starts the
controller from other random draws, 0.2 mm away after LeRobot's settle steps, so it is not used).

The context is kept only when the XML's <asset> section is unchanged (else a fresh one is made, as before),
and only within one reset. Two sims in one thread each render and free in their own GL context
(`core.sim.libero` makes it current first): robosuite's own reset frees the old context in whichever
one is current, and the other sim then renders black.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET


def _assets(env) -> bytes:
    """What the render context was built from: the scene XML's meshes, textures and materials."""
    return ET.tostring(ET.fromstring(env.model.get_xml()).find("asset"))


def free(ctx) -> None:
    """Free a robosuite render context in its own GL context. MuJoCo deletes the context's textures and
    buffers by their GL names in whichever context is current: another sim's, if it was made later in this
    thread, which then renders black."""
    ctx.gl_ctx.make_current()
    ctx.con.free()
    ctx.gl_ctx.free()


def _keeps(env) -> bool:
    """Whether this reset keeps the context. It holds no reference to the old one: robosuite's reset frees it
    when the old sim lets go of it, and a context freed after the new one is current deletes the new one's
    textures and buffers (the images come out corrupted and differ from render to render)."""
    sim = getattr(env, "sim", None)
    hard = env.hard_reset and not env.deterministic_reset
    return (hard and sim is not None and sim._render_context_offscreen is not None
            and getattr(env, "keep_render_context", True))


def install() -> None:
    """Make every robosuite env of this process keep its render context across hard resets (idempotent).
    An env with `keep_render_context = False` resets as robosuite does (the reference in tests)."""
    from robosuite.environments.base import MujocoEnv

    if getattr(MujocoEnv.reset, "_keeps_render_context", False):
        return
    reset = MujocoEnv.reset

    def reset_keeping_context(self):
        if not _keeps(self):
            return reset(self)
        ctx, self.sim._render_context_offscreen = self.sim._render_context_offscreen, None
        before = _assets(self)  # robosuite's sim.free() now frees all but the context

        def initialize_sim(xml_string=None):
            type(self)._initialize_sim(self, xml_string)
            ctx.gl_ctx.make_current()
            if _assets(self) == before:
                self.sim.forward()  # what a new context's constructor does to the sim
                self.sim.add_render_context(ctx)
                ctx.sim, ctx.model, ctx.data = self.sim, self.sim.model, self.sim.data
            else:  # robosuite makes a fresh one; this one is freed in its own GL context
                free(ctx)

        self._initialize_sim = initialize_sim  # this reset only: the instance attribute goes in `finally`
        try:
            return reset(self)
        finally:
            del self._initialize_sim

    reset_keeping_context._keeps_render_context = True
    MujocoEnv.reset = reset_keeping_context
