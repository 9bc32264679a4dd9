"""robosuite's hard reset, without re-uploading the scene to the GL context.

A hard reset (robosuite's default, and LIBERO's) rebuilds the MjSim from the task's XML and, with it, the
offscreen render context: every mesh and texture of the scene (1.0 M vertices and 147 MB of textures in
libero_object) is uploaded to OpenGL again, 2.7 s of a 3.9 s reset with software GL on a 2-core AMD EPYC.
The new model is built from the same asset files, so the old context can draw it: it is handed to the new
sim instead. The physics is robosuite's own hard reset (a soft reset would be 10x faster but starts the
controller from other random draws, 0.2 mm away after LeRobot's settle steps, so it is not used).

The context is kept only when the XML's <asset> section is unchanged (else a fresh one is made, as before),
and only within one reset. Every context is freed in its own GL context (`core.sim.libero` makes it current
before rendering, too): robosuite frees one in whichever is current, deleting that one's textures and
buffers by their GL names, so a second sim in the thread rendered black or corrupted after the first one's
reset, close or garbage collection.
"""

from __future__ import annotations

import sys
import threading
import weakref
import xml.etree.ElementTree as ET

_current = threading.local()  # .gl_ctx: weakref to the GL context made current last in this thread


def _assets(env) -> bytes:
    """What the render context was built from: the scene XML's meshes, textures and materials."""
    return ET.tostring(ET.fromstring(env.model.get_xml()).find("asset"))


def free_render_context(ctx) -> None:
    """Free a robosuite render context in its own GL context (once), then make current again the one that
    was current before. MuJoCo deletes the context's textures and buffers by their GL names in whichever
    context is current: another sim's, if it was made later in this thread."""
    if getattr(ctx, "_freed", False) or sys.is_finalizing():  # at exit the GL library goes first: the OS frees
        return
    ctx._freed = True
    before = getattr(_current, "gl_ctx", lambda: None)()
    ctx.gl_ctx.make_current()
    ctx.con.free()
    ctx.gl_ctx.free()
    if before is not None and before is not ctx.gl_ctx and getattr(before, "_context", None):  # not freed since
        before.make_current()


def _keeps(env) -> bool:
    """Whether this reset keeps the context. It holds no reference to the old one: robosuite's reset frees it
    when the old sim lets go of it, and a context freed after the new one is current deletes the new one's
    textures and buffers (the images come out corrupted and differ from render to render)."""
    sim = getattr(env, "sim", None)
    hard = env.hard_reset and not env.deterministic_reset
    return (hard and sim is not None and sim._render_context_offscreen is not None
            and getattr(env, "keep_render_context", True))


def keep_render_contexts() -> None:
    """Make every robosuite env of this process keep its render context across hard resets, and every render
    context free in its own GL context (idempotent). An env with `keep_render_context = False` resets as
    robosuite does, its old context freed as above (the reference in tests)."""
    from robosuite.environments.base import MujocoEnv
    from robosuite.utils import binding_utils

    if getattr(MujocoEnv.reset, "_keeps_render_context", False):
        return
    make_current = binding_utils.GLContext.make_current

    def make_current_tracked(gl_ctx):
        make_current(gl_ctx)
        _current.gl_ctx = weakref.ref(gl_ctx)

    binding_utils.GLContext.make_current = make_current_tracked
    binding_utils.MjRenderContext.__del__ = free_render_context  # robosuite's: in whichever context is current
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
                free_render_context(ctx)

        self._initialize_sim = initialize_sim  # this reset only: the instance attribute goes in `finally`
        try:
            return reset(self)
        finally:
            del self._initialize_sim

    reset_keeping_context._keeps_render_context = True
    MujocoEnv.reset = reset_keeping_context
