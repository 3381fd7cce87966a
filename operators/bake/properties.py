"""The bake settings as Blender properties, defined once.

The operator (operator.py, ``radiosity.bake``) and the panel's ``Scene.radiosity``
(ui/props.py) both take their bake settings from `bake_properties()`, so the
names, enum items, defaults (from settings.BakeSettings) and ranges cannot drift
apart. ``BAKE_KEYS`` are the names; each is a settings.BakeSettings field.
"""
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ...solver.options import METHODS
from ..bridge.export import RECEIVER_ITEMS, TWO_SIDED_ITEMS
from .settings import BakeSettings

METHOD_HELP = {
    "auto": "The fastest route: Gauss-Seidel on the whole matrix when it fits, else interleaving "
            "with the session balance measured on the fly",
    "interleaved": "Sessions of S shots then G gathers (the paper's method)",
    "shooting": "Progressive refinement (Southwell)",
    "overshooting": "Shooting with overshooting (Feda & Purgathofer)",
    "gathering": "Gauss-Seidel sweeps",
    "exact": "Dense direct solve (small scenes)",
}


def bake_properties() -> dict:
    """{name: property}, built fresh on each call (each class registers its own)."""
    d = BakeSettings()
    return {
        "method": EnumProperty(name="Method", default=d.method,
                               items=[(m, m.capitalize(), METHOD_HELP.get(m, m)) for m in METHODS]),
        "shots_per_session": IntProperty(name="Shots per Session", default=d.shots_per_session, min=1,
                                         soft_max=10000, description="S: shots before each round of gathers"),
        "gathers_per_session": IntProperty(name="Gathers per Session", default=d.gathers_per_session,
                                           min=0, soft_max=10000,
                                           description="G: least-covered elements that gather per session"),
        "max_steps": IntProperty(name="Max Steps", default=d.max_steps, min=0,
                                 description="Stop after this many shots + gathers"),
        "tolerance": FloatProperty(name="Tolerance", default=d.tolerance, min=0.0, max=1.0, precision=6,
                                   description="Stop when unshot energy / emitted energy is below this"),
        "time_limit": FloatProperty(name="Time Limit", default=d.time_limit, min=0.0, unit="TIME_ABSOLUTE",
                                    description="Seconds of iteration, 0 = no limit"),
        "max_element_size": FloatProperty(name="Max Element Size", default=d.max_element_size, min=0.0,
                                          unit="LENGTH", description="Longest element edge, 0 = faces as they are"),
        "adaptive_levels": IntProperty(name="Adaptive Levels", default=d.adaptive_levels, min=0, soft_max=5,
                                       description="Refine where the light changes fast and solve again, this "
                                                   "many times (0 = off; the live bake runs them blocking)"),
        "adaptive_threshold": FloatProperty(name="Adaptive Threshold", default=d.adaptive_threshold,
                                            min=1e-6, soft_max=1.0, precision=3,
                                            description="Split elements whose relative step of incident light "
                                                        "to a neighbour exceeds this"),
        "min_element_size": FloatProperty(name="Min Element Size", default=d.min_element_size, min=0.0,
                                          unit="LENGTH", description="Adaptive splits stop at this edge length"),
        "max_elements": IntProperty(name="Max Elements", default=d.max_elements, min=1,
                                    description="Adaptive element budget (the highest contrast is split first)"),
        "attribute": StringProperty(name="Attribute", default=d.attribute,
                                    description="Color attribute (corner, float) the bake writes"),
        "smooth": BoolProperty(name="Smooth", default=d.smooth,
                               description="Area-weighted average at vertices (off: flat per element)"),
        "to_new_meshes": BoolProperty(name="Bake to New Meshes", default=d.to_new_meshes,
                                      description="Write element-level copies into the 'Radiosity Bake' collection"),
        "reference": BoolProperty(name="Reference", default=d.reference,
                                  description="Also compute the exact solution: true p-error while baking"),
        "receivers": EnumProperty(name="Receivers", default=d.receivers, items=RECEIVER_ITEMS),
        "two_sided": EnumProperty(name="Two-Sided", default=d.two_sided, items=TWO_SIDED_ITEMS),
        "single_user": BoolProperty(name="Single User", default=d.single_user,
                                    description="Linked duplicates: give each written object its own mesh"),
    }


BAKE_KEYS = tuple(bake_properties())


def with_bake_properties(cls):
    """Class decorator: the bake settings first, then the class's own properties."""
    own = dict(cls.__dict__.get("__annotations__", {}))
    cls.__annotations__ = {**bake_properties(), **own}
    return cls


def settings_of(owner, **override) -> BakeSettings:
    """pipeline.BakeSettings from an operator or Scene.radiosity."""
    return BakeSettings(**{**{k: getattr(owner, k) for k in BAKE_KEYS}, **override})
