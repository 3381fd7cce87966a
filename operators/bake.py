"""The bake operator, ``bpy.ops.radiosity.bake()`` (blocking; progress lines in background)."""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..solver.options import METHODS
from ..solver.scene import SceneError
from .export import ExportError
from .pipeline import BakeSettings, ProgressPrinter, run_bake, write_report
from .writeback import WritebackError

_D = BakeSettings()

_METHOD_HELP = {
    "interleaved": "Sessions of S shots then G gathers (the paper's method)",
    "shooting": "Progressive refinement (Southwell)",
    "overshooting": "Shooting with overshooting (Feda & Purgathofer)",
    "gathering": "Gauss-Seidel sweeps",
    "exact": "Dense direct solve (small scenes)",
}


class RADIOSITY_OT_bake(bpy.types.Operator):
    """Bake diffuse radiosity of the scene into a colour attribute"""
    bl_idname = "radiosity.bake"
    bl_label = "Bake Radiosity"
    bl_options = {"REGISTER", "UNDO"}

    method: EnumProperty(
        name="Method", default=_D.method,
        items=[(m, m.capitalize(), _METHOD_HELP.get(m, m)) for m in METHODS])
    shots_per_session: IntProperty(name="Shots per Session", default=_D.shots_per_session, min=1)
    gathers_per_session: IntProperty(name="Gathers per Session", default=_D.gathers_per_session, min=0)
    max_steps: IntProperty(name="Max Steps", default=_D.max_steps, min=0)
    tolerance: FloatProperty(name="Tolerance", default=_D.tolerance, min=0.0, precision=6,
                             description="Stop when unshot energy / emitted energy is below this")
    time_limit: FloatProperty(name="Time Limit", default=_D.time_limit, min=0.0, unit="TIME_ABSOLUTE",
                              description="Seconds of iteration, 0 = no limit")
    max_element_size: FloatProperty(name="Max Element Size", default=_D.max_element_size, min=0.0,
                                    unit="LENGTH", description="Longest element edge, 0 = no subdivision")
    attribute: StringProperty(name="Attribute", default=_D.attribute)
    smooth: BoolProperty(name="Smooth", default=_D.smooth,
                         description="Area-weighted average at vertices (off: flat per element)")
    to_new_meshes: BoolProperty(name="Bake to New Meshes", default=_D.to_new_meshes,
                                description="Write element-level copies into the 'Radiosity Bake' collection")
    reference: BoolProperty(name="Reference", default=_D.reference,
                            description="Also compute the exact solution and the p-error history")
    report_path: StringProperty(name="Report", default="", subtype="FILE_PATH",
                           description="Write a JSON report here (empty: none)")

    def settings(self) -> BakeSettings:
        return BakeSettings(
            method=self.method, shots_per_session=self.shots_per_session,
            gathers_per_session=self.gathers_per_session, max_steps=self.max_steps,
            tolerance=self.tolerance, time_limit=self.time_limit,
            max_element_size=self.max_element_size, attribute=self.attribute,
            smooth=self.smooth, to_new_meshes=self.to_new_meshes, reference=self.reference)

    def execute(self, context):
        background = bpy.app.background
        printer = ProgressPrinter(enabled=background)
        wm = context.window_manager

        def progress(p):
            printer(p)
            if not background:     # blocking for now: the cursor's progress number only
                wm.progress_update(int(100 * (1.0 - min(1.0, max(0.0, p.unshot)))))
            return False

        if not background:
            wm.progress_begin(0, 100)
        try:
            outcome = run_bake(self.settings(), context.evaluated_depsgraph_get(), progress)
            if self.report_path:
                write_report(bpy.path.abspath(self.report_path), outcome.report)
        except (ExportError, WritebackError, SceneError, ValueError, OSError) as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        finally:
            if not background:
                wm.progress_end()
        for w in outcome.warnings:
            self.report({"WARNING"}, w)
        r = outcome.report
        self.report({"INFO"}, f"Radiosity: {r['scene']['elements']} elements, "
                              f"{r['timings']['total']:.2f} s, {r['result']['stop_reason']}")
        return {"FINISHED"}


classes = (RADIOSITY_OT_bake,)


def register():
    for c in classes:
        bpy.utils.register_class(c)


def unregister():
    for c in reversed(classes):
        bpy.utils.unregister_class(c)
