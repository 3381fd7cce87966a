"""The panel's buttons in a Blender without matplotlib (Blender ships none): bake,
the error views, their legend and the Convergence Plot, run in a subprocess whose
imports of matplotlib fail; the CLI's convergence PNG falls back to numpy."""
import os
import subprocess
import sys
import textwrap
import zlib

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import package_path  # noqa: E402
from interleaved_radiosity.operators.show import plot, views  # noqa: E402

SCRIPT = textwrap.dedent('''
    import sys

    class NoMatplotlib:
        """Every import of matplotlib fails, as in a plain Blender."""
        def find_spec(self, name, path=None, target=None):
            if name == "matplotlib" or name.startswith("matplotlib."):
                raise ImportError(f"No module named {name!r} (blocked by the test)")
            return None

    sys.meta_path.insert(0, NoMatplotlib())
    for m in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        del sys.modules[m]

    import os
    import numpy as np
    import bpy
    import interleaved_radiosity
    from interleaved_radiosity.operators.bridge import build
    from interleaved_radiosity.operators.show import convergence, views
    from interleaved_radiosity.ui import panel

    assert views.Figure is None
    bpy.ops.wm.read_homefile(use_empty=True)
    interleaved_radiosity.register()
    build.new_cornell_scene(0.25)
    scene = bpy.context.scene
    assert bpy.ops.radiosity.bake(method="shooting", max_steps=40, tolerance=0.0) == {"FINISHED"}
    for view in ("ESTIMATED", "FFA", "BAKE"):
        assert bpy.ops.radiosity.view(view=view) == {"FINISHED"}, view
    assert bpy.ops.radiosity.reference() == {"FINISHED"}
    assert bpy.ops.radiosity.view(view="PERROR") == {"FINISHED"}
    lines = views.legend(scene.radiosity)
    assert lines and all(isinstance(t, str) and t for t in lines)
    assert bpy.ops.radiosity.convergence() == {"FINISHED"}
    img = bpy.data.images[convergence.IMAGE_NAME]
    px = np.empty(img.size[0] * img.size[1] * 4, np.float32)
    img.pixels.foreach_get(px)
    rgb = px.reshape(-1, 4)[:, :3]
    print("NONWHITE", int((rgb.min(1) < 0.9).sum()), "COLOURED", int((np.ptp(rgb, axis=1) > 0.3).sum()))
    png = os.path.join(sys.argv[1], "convergence.png")
    from interleaved_radiosity.operators.bake import state
    views.convergence_plot(png, [{"step": i, "seconds": 0.1 * i, "unshot": 0.5 ** i,
                                  "perror": {"all": {"mean": 0.3 * 0.6 ** i}}} for i in range(20)])
    print("PNG", os.path.getsize(png))
    assert not any(m == "matplotlib" or m.startswith("matplotlib.") for m in sys.modules)
    print("OK")
''')


def test_panel_buttons_without_matplotlib(tmp_path):
    env = dict(os.environ)
    if package_path.PACKAGE_DIR:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [package_path.PACKAGE_DIR, env.get("PYTHONPATH")]))
    r = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], capture_output=True, text=True,
                       env=env, timeout=600)
    assert r.returncode == 0 and "OK" in r.stdout, r.stdout[-2000:] + r.stderr[-4000:]
    # the script's own "KEY value ..." lines (the bake prints its progress lines too)
    keyed = [ln.split() for ln in r.stdout.splitlines() if ln.split() and ln.split()[0].isupper()]
    words = {k: v for parts in keyed for k, v in zip(parts[::2], parts[1::2])}
    assert int(words["NONWHITE"]) > 2000 and int(words["COLOURED"]) > 200
    assert _png_pixels(tmp_path / "convergence.png").min() < 128


def _png_pixels(path):
    """Decode the (filter 0, RGBA 8-bit) PNG that plot.png_bytes writes."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    i, idat = 8, b""
    while i < len(data):
        n = int.from_bytes(data[i:i + 4], "big")
        if data[i + 4:i + 8] == b"IDAT":
            idat += data[i + 8:i + 8 + n]
        i += 12 + n
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + 4 * w)
    assert (raw[:, 0] == 0).all()
    return raw[:, 1:].reshape(h, w, 4)


def test_cli_png_falls_back_to_numpy(tmp_path, monkeypatch):
    monkeypatch.setattr(views, "Figure", None)
    hist = [{"step": i, "seconds": 0.1 * i, "unshot": 0.5 ** i, "perror": {"all": {"mean": 0.3 * 0.6 ** i}}}
            for i in range(20)]
    path = tmp_path / "plot.png"
    assert views.convergence_plot(str(path), hist, "Cornell box") == str(path)
    px = _png_pixels(path)
    assert px.shape == (400, 1000, 4) and (px[..., 3] == 255).all()
    rgb = px[..., :3].astype(int)
    assert (rgb.min(2) < 128).sum() > 2000               # axes, ticks, text
    assert (np.ptp(rgb, axis=2) > 80).sum() > 200        # the coloured lines
    views.convergence_plot(str(path), [], "empty")       # no p-error history: still a picture
    assert _png_pixels(path)[..., :3].min() < 128
    # Blender reads it as well
    img = bpy.data.images.load(str(path))
    try:
        assert tuple(img.size) == (1000, 400)
    finally:
        bpy.data.images.remove(img)


def test_rasteriser_draws_what_it_is_given():
    empty = plot.plot_rgba([{"xlabel": "x", "series": []}], "", 300, 200, "no bake yet")
    one = plot.plot_rgba([{"xlabel": "x", "series": [("a", [0, 1, 2], [1.0, 0.1, 0.01], False)]}],
                         "", 300, 200)
    single = plot.plot_rgba([{"xlabel": "x", "series": [("a", [3], [0.5], False)]}], "", 300, 200)
    for px in (empty, one, single):
        assert px.shape == (200, 300, 4) and px.dtype == np.uint8
    blue = np.array(plot.PALETTE[0])
    assert (np.abs(one[..., :3].astype(int) - blue).sum(2) == 0).sum() > 100
    assert (np.abs(single[..., :3].astype(int) - blue).sum(2) == 0).sum() >= 9    # a marker
    assert not (np.abs(empty[..., :3].astype(int) - blue).sum(2) == 0).any()
