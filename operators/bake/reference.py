"""Compute reference: the exact solution B* of the last bake's discrete system,
so the p-error view and statistics show the true error.

It re-solves the bake's own exported arrays with the same element size (element
building is deterministic, so the elements match one for one) by the dense
direct solve: n^2 memory, n^3 time. On large scenes invoke() asks first, with an
estimate of both.
"""
from __future__ import annotations

import dataclasses

import bpy

from ...solver.iterate.error import perror_stats
from ...solver.scene import SceneError
from ...solver.solve import Solver
from . import state

CONFIRM_ELEMENTS = 2000      # above this, ask before spending the memory and time
FLOPS = 5e9                  # LU speed assumed for the time estimate (2 cores, numpy BLAS)


def cost(ses):
    """(n, MB, seconds) estimate for the exact solve of the session's elements."""
    res = ses.result
    n = int(res.elements.n)
    mb = 3 * 8 * n * n / 2**20           # G, F and the LU copy, float64 (as the solver counts)
    ff = float(res.timings.get("form_factors") or 0.0)
    rows = max(int(res.stats.get("rows_computed") or 0), 1)
    ff_all = ff if ff > 0 and rows <= 1 else ff * max(1.0, n / rows)
    return n, mb, ff_all + (2 / 3) * n**3 / FLOPS


def compute_reference(ses):
    opts = dataclasses.replace(ses.settings.solve_options(), method="exact", reference=False)
    # the bake's own split: an adaptive bake refined some triangles beyond max_element_size
    s = Solver(ses.export.arrays, opts, split=getattr(ses.result.elements, "split", None))
    if s.elements.n != ses.result.elements.n:
        raise ValueError("the scene's elements changed since the bake: bake again")
    s.advance()
    ref = s.result().radiosity
    ses.reference = ref
    el = ses.result.elements
    return perror_stats(ses.result.radiosity, ref, el.area)


class RADIOSITY_OT_reference(bpy.types.Operator):
    """Exact solve of the last bake's elements (n^2 memory), for the true p-error"""
    bl_idname = "radiosity.reference"
    bl_label = "Compute Reference"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        return state.allow(cls, state.session_refusal(
            context.scene, "the reference is computed for the last bake of this session"))

    def invoke(self, context, event):
        n, mb, secs = cost(state.SESSIONS[context.scene.name])
        if n <= CONFIRM_ELEMENTS:
            return self.execute(context)
        return context.window_manager.invoke_confirm(   # title, message: Blender 4.1+
            self, event, title="Compute Reference?",
            message=f"{n:,} elements: about {mb:,.0f} MB and {secs:,.0f} s", confirm_text="Compute")

    def execute(self, context):
        ses = state.SESSIONS[context.scene.name]
        try:
            stats = compute_reference(ses)
        except (SceneError, ValueError, MemoryError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        st = context.scene.radiosity_stats
        st.has_perror, st.perror = True, stats["all"]["mean"]
        if ses.runs:
            ses.runs[-1].perror[-1] = stats["all"]["mean"]
        self.report({"INFO"}, f"Radiosity: reference computed, p-error mean {stats['all']['mean']:.3e}, "
                              f"max {stats['all']['max']:.3e}")
        return {"FINISHED"}


classes = (RADIOSITY_OT_reference,)


# Blender's own helper: registers in order, unregisters in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)
