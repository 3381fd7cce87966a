"""Error views, reference and the convergence image with the bpy wheel."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import attribute, scene_meshes as meshes  # noqa: E402

import interleaved_radiosity  # noqa: E402
from interleaved_radiosity.operators.bake import reference, state  # noqa: E402
from interleaved_radiosity.operators.bridge import build  # noqa: E402
from interleaved_radiosity.operators.show import convergence, views  # noqa: E402

CELL = 0.25


@pytest.fixture
def baked():
    bpy.ops.wm.read_homefile(use_empty=True)
    interleaved_radiosity.register()
    build.new_cornell_scene(CELL)
    # shooting stopped early: a visibly unconverged result, so every view has structure
    assert bpy.ops.radiosity.bake(method="shooting", max_steps=40, tolerance=0.0) == {"FINISHED"}
    yield bpy.context.scene
    state.SESSIONS.clear()
    interleaved_radiosity.unregister()
    bpy.ops.wm.read_homefile(use_empty=True)


def test_signed_colours_convention():
    p = np.array([[-0.1, 0, 0], [0.1, 0, 0], [0, 0, 0], [-0.01, 0.001, 0], [0.5, -0.9, 0.2]])
    c = views.signed_colours(p, "ALL", scale=0.1, log=False)
    assert c[0, 2] > c[0, 0] and c[1, 0] > c[1, 2]          # blue under-lit, red over-lit
    np.testing.assert_allclose(c[2], 0)                      # no error: black
    assert c[3].max() < c[0].max()                           # intensity by magnitude
    assert c[4, 2] > c[4, 0]                                 # combined: the largest |p| (-0.9) wins
    r = views.signed_colours(p, "R", scale=0.1, log=False)
    assert r[4, 0] > r[4, 2]                                 # red channel alone: +0.5 over-lit
    lg = views.signed_colours(np.array([[-1e-3, 0, 0], [-1e-2, 0, 0]]), "R", 0.1, True)
    assert 0 < lg[0].max() < lg[1].max() < 1                 # log: decades below full scale visible
    assert views.intensity([1e-9], 0.1, True)[0] == 0


def test_ffa_colours():
    c = views.ffa_colours(np.array([0.2, 0.9, 1e30, 0.5]), gatherers=1)
    np.testing.assert_allclose(c[0], views.GATHERER)
    np.testing.assert_allclose(c[2], views.SHOOTER)
    np.testing.assert_allclose(c[1], 0.9)


def test_views_write_their_attributes_and_never_touch_the_bake(baked):
    before = {o.name: attribute(o).copy() for o in meshes()}
    assert bpy.ops.radiosity.reference.poll()
    assert bpy.ops.radiosity.reference() == {"FINISHED"}
    st = baked.radiosity_stats
    assert st.has_perror and st.perror > 1e-3                # 40 shots: far from converged
    for view in ("PERROR", "ESTIMATED", "FFA"):
        assert bpy.ops.radiosity.view(view=view) == {"FINISHED"}
        name = views.view_attribute("Radiosity", view)
        assert st.view == view
        for o in meshes():
            attr = o.data.color_attributes[name]
            assert attr.domain == "CORNER" and attr.data_type == "FLOAT_COLOR"
            assert o.data.color_attributes.active_color_name == name
            c = attribute(o, name)
            assert np.isfinite(c).all() and (c >= 0).all() and (c[:, :3] <= 1).all()
        allc = np.concatenate([attribute(o, name)[:, :3] for o in meshes()])
        assert allc.std(0).max() > 0, f"{view} is uniform"
        if view == "PERROR":         # shooting never overshoots: under-lit (blue) only
            assert allc[:, 2].sum() > 0 and allc[:, 2].sum() > 5 * allc[:, 0].sum()
    assert bpy.ops.radiosity.view(view="BAKE") == {"FINISHED"}
    assert st.view == ""
    for o in meshes():
        assert o.data.color_attributes.active_color_name == "Radiosity"
        np.testing.assert_array_equal(attribute(o), before[o.name])


def test_perror_view_needs_a_reference(baked):
    with pytest.raises(RuntimeError, match="no reference"):
        bpy.ops.radiosity.view(view="PERROR")


def test_reference_matches_the_bake_when_converged(baked):
    assert bpy.ops.radiosity.bake(method="gathering", tolerance=1e-9) == {"FINISHED"}
    ses = state.SESSIONS[baked.name]
    n, mb, secs = reference.cost(ses)
    assert n == ses.result.elements.n and mb == pytest.approx(3 * 8 * n * n / 2**20) and secs >= 0
    stats = reference.compute_reference(ses)
    assert stats["all"]["max"] < 1e-4 and ses.reference_kind == "exact"


def test_reference_of_a_hierarchy_bake_is_the_tight_hierarchy(baked):
    """A bake that used the hierarchy gets the hierarchy at a tighter link
    tolerance as its reference (solver/reference.py), from the same elements."""
    assert bpy.ops.radiosity.bake(method="auto", storage="hierarchy", tolerance=1e-7,
                                  max_element_size=0.1) == {"FINISHED"}
    ses = state.SESSIONS[baked.name]
    assert ses.result.stats["storage"] == "hierarchy"
    assert reference.kind(ses) == "hierarchy"
    n, mb, secs = reference.cost(ses)
    assert n == ses.result.elements.n and 0 < mb < 3 * 8 * n * n / 2**20 and secs > 0
    stats = reference.compute_reference(ses)
    assert ses.reference_kind == "hierarchy" and ses.reference.shape == ses.result.radiosity.shape
    # converged bake, tighter links: close (on a box this small most links are element pairs either way)
    assert stats["all"]["mean"] < 0.02
    assert bpy.ops.radiosity.view(view="PERROR") == {"FINISHED"}


def test_reference_over_the_budget_falls_back_to_the_tight_hierarchy(baked):
    """A matrix bake whose exact solve does not fit the memory budget."""
    assert bpy.ops.radiosity.bake(method="gathering", tolerance=1e-7) == {"FINISHED"}
    ses = state.SESSIONS[baked.name]
    n = ses.result.elements.n
    small = {"threads": 2, "memory_budget_mb": 3 * 8 * n * n / 2**20 / 2}
    assert ses.result.stats["storage"] == "matrix"
    assert reference.kind(ses) == "exact" and reference.kind(ses, small) == "hierarchy"
    assert reference.cost(ses, small)[1] > 0
    stats = reference.compute_reference(ses, small)
    assert ses.reference_kind == "hierarchy" and stats["all"]["mean"] < 0.02


def test_reference_with_the_bake_gives_perror_history(baked):
    assert bpy.ops.radiosity.bake(method="interleaved", tolerance=1e-4, reference=True) == {"FINISHED"}
    st = baked.radiosity_stats
    assert st.has_perror and st.perror < 1e-2
    assert bpy.ops.radiosity.view(view="PERROR") == {"FINISHED"}


def test_convergence_image_size_and_content(baked):
    assert bpy.ops.radiosity.bake(method="interleaved", tolerance=1e-4, reference=True) == {"FINISHED"}
    assert len(state.SESSIONS[baked.name].runs) == 2
    assert bpy.ops.radiosity.convergence() == {"FINISHED"}
    img = bpy.data.images[convergence.IMAGE_NAME]
    assert tuple(img.size) == (convergence.WIDTH, convergence.HEIGHT)
    px = np.empty(img.size[0] * img.size[1] * 4, np.float32)
    img.pixels.foreach_get(px)
    rgb = px.reshape(-1, 4)[:, :3]
    assert rgb.std() > 0.05                                  # not blank
    assert (rgb.min(1) < 0.5).mean() > 0.005                 # lines and text drawn on white
    # coloured plot lines, not only black text
    assert (np.ptp(rgb, axis=1) > 0.3).sum() > 200
    # a second plot reuses the image
    assert bpy.ops.radiosity.convergence() == {"FINISHED"}
    assert len([i for i in bpy.data.images if i.name.startswith(convergence.IMAGE_NAME)]) == 1


def test_convergence_rgba_without_runs():
    rgba = convergence.render_rgba([], 400, 200)
    assert rgba.shape == (200, 400, 4) and rgba.dtype == np.uint8
