"""The bake settings as Blender properties, defined once.

The operator (operator.py, ``radiosity.bake``) and the panel's ``Scene.radiosity``
(ui/props.py) both take their bake settings from `bake_properties()`, so the
names, enum items, defaults (from settings.BakeSettings) and ranges cannot drift
apart. ``BAKE_KEYS`` are the names; each is a settings.BakeSettings field.

The operator reads the scene's settings (as Blender's own bake does): its
properties are there for scripts (``bpy.ops.radiosity.bake(method='auto')``),
skipped when saving, and only a property a caller set overrides the scene's.
"""
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ...solver.options import METHODS
from ..bridge.export import RECEIVER_ITEMS, TWO_SIDED_ITEMS
from .settings import BakeSettings

# (label, description) per method: the labels are the names the docs use
METHOD_ITEMS = {
    "auto": ("Automatic", "The fastest route: Gauss-Seidel on the whole matrix when it fits, else "
                          "interleaving with the session balance measured on the fly"),
    "interleaved": ("Interleaved", "Sessions of S shots then G gathers (the paper's method)"),
    "shooting": ("Progressive Shooting", "Progressive refinement: the element with the most unshot "
                                         "energy shoots next (Southwell)"),
    "overshooting": ("Overshooting", "Shooting that also shoots an estimate of the ambient light "
                                     "(Feda & Purgathofer): fewer steps on bright rooms"),
    "gathering": ("Gathering", "Gauss-Seidel sweeps: every element gathers from all others"),
    "exact": ("Exact", "Dense direct solve: n^2 memory, for small scenes and reference values"),
}


QUALITY_ITEMS = [
    ("FULL", "Full", "Every corner evaluated at its own point (the final gather): the most accurate bake"),
    ("DRAFT", "Draft", "Faster and rougher: the corners gathered at their point only near other geometry "
                       "(edges, contacts), the rest smoothed from the elements; the hierarchy's coarser links "
                       "and a looser stop (tolerance at least 1e-3)"),
]

STORAGE_ITEMS = [
    ("auto", "Automatic", "The full matrix while it fits in memory (about 55,000 elements), the hierarchy beyond"),
    ("matrix", "Full Matrix", "A form factor for every pair of elements: exact for the elements, memory grows as n^2"),
    ("hierarchy", "Hierarchy", "Links between clusters of elements: memory and time grow about linearly "
                               "(no per-corner final gather yet)"),
]


def bake_properties(skip_save=False) -> dict:
    """{name: property}, built fresh on each call (each class registers its own).
    `skip_save`: the operator's copy (its values are not remembered between calls)."""
    d = BakeSettings()
    o = {"options": {"SKIP_SAVE"}} if skip_save else {}
    return {
        "quality": EnumProperty(name="Quality", default=d.quality, items=QUALITY_ITEMS,
                                description="Full: the most accurate bake; Draft: a quicker, rougher one", **o),
        "method": EnumProperty(name="Method", default=d.method, description="How the radiosity system is solved",
                               items=[(m, *METHOD_ITEMS[m]) for m in METHODS], **o),
        "storage": EnumProperty(name="Solver", default=d.storage, items=STORAGE_ITEMS,
                                description="Form factors between every pair of elements, or links between "
                                            "clusters of elements (large scenes)", **o),
        "shots_per_session": IntProperty(name="Shots per Session", default=d.shots_per_session, min=1,
                                         soft_max=10000, description="S: shots before each round of gathers", **o),
        "gathers_per_session": IntProperty(name="Gathers per Session", default=d.gathers_per_session,
                                           min=0, soft_max=10000,
                                           description="G: least-covered elements that gather per session", **o),
        "max_steps": IntProperty(name="Max Steps", default=d.max_steps, min=0, soft_max=1_000_000,
                                 description="Stop after this many shots + gathers", **o),
        "tolerance": FloatProperty(name="Tolerance", default=d.tolerance, min=0.0, max=1.0,
                                   soft_min=1e-6, soft_max=0.1, precision=6,
                                   description="Stop when the unshot energy falls below this fraction of the "
                                               "emitted energy (1e-4 = 0.01%)", **o),
        "time_limit": FloatProperty(name="Time Limit", default=d.time_limit, min=0.0, soft_max=600.0,
                                    subtype="TIME_ABSOLUTE", unit="TIME_ABSOLUTE",
                                    description="Seconds of iteration, 0 = no limit", **o),
        "max_element_size": FloatProperty(name="Max Element Size", default=d.max_element_size, min=0.0,
                                          soft_max=10.0, subtype="DISTANCE", unit="LENGTH",
                                          description="Longest element edge, 0 = faces as they are. Smaller "
                                                      "elements give sharper shadows and cost more", **o),
        "coarse_divisions": FloatProperty(name="Split Large Faces", default=d.coarse_divisions, min=0.0,
                                          soft_max=50.0,
                                          description="Faces longer than the scene's size divided by this are "
                                                      "split (a room imported as one quad per wall), 0 = off", **o),
        "adaptive_levels": IntProperty(name="Adaptive Levels", default=d.adaptive_levels, min=0, soft_max=5,
                                       description="Refine where the light changes fast and solve again, this "
                                                   "many times (0 = off; the live bake runs them blocking)", **o),
        "adaptive_threshold": FloatProperty(name="Adaptive Threshold", default=d.adaptive_threshold,
                                            min=1e-6, soft_min=0.01, soft_max=1.0, precision=3,
                                            description="Split elements whose relative step of incident light "
                                                        "to a neighbor exceeds this", **o),
        "min_element_size": FloatProperty(name="Min Element Size", default=d.min_element_size, min=0.0,
                                          soft_max=1.0, subtype="DISTANCE", unit="LENGTH",
                                          description="Adaptive splits stop at this edge length", **o),
        "max_elements": IntProperty(name="Max Elements", default=d.max_elements, min=1, soft_min=100,
                                    soft_max=100_000,
                                    description="Adaptive element budget (the highest contrast is split first)", **o),
        "attribute": StringProperty(name="Attribute", default=d.attribute,
                                    description="Color attribute (corner, float) the bake writes", **o),
        "smooth": BoolProperty(name="Smooth", default=d.smooth,
                               description="Area-weighted average at vertices (off: flat per element)", **o),
        "to_new_meshes": BoolProperty(name="Bake to New Meshes", default=d.to_new_meshes,
                                      description="Write element-level copies into the 'Radiosity Bake' "
                                                  "collection instead of the objects' own meshes", **o),
        "reference": BoolProperty(name="Reference", default=d.reference,
                                  description="Also compute the exact solution: true p-error while baking", **o),
        "receivers": EnumProperty(name="Receivers", default=d.receivers, items=RECEIVER_ITEMS,
                                  description="Which objects receive light; the others still cast shadows", **o),
        "two_sided": EnumProperty(name="Two-Sided", default=d.two_sided, items=TWO_SIDED_ITEMS,
                                  description="Which faces receive light on both sides", **o),
        "single_user": BoolProperty(name="Single User", default=d.single_user,
                                    description="Linked duplicates: give each written object its own mesh", **o),
    }


BAKE_KEYS = tuple(bake_properties())


def with_bake_properties(cls=None, *, skip_save=False):
    """Class decorator: the bake settings first, then the class's own properties."""
    def wrap(cls):
        own = dict(cls.__dict__.get("__annotations__", {}))
        cls.__annotations__ = {**bake_properties(skip_save), **own}
        return cls
    return wrap(cls) if cls is not None else wrap


def settings_of(owner, **override) -> BakeSettings:
    """pipeline.BakeSettings from an operator or Scene.radiosity."""
    return BakeSettings(**{**{k: getattr(owner, k) for k in BAKE_KEYS}, **override})
