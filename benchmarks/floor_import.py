"""The furnished floor brought in through Blender's own OBJ importer (issue 13).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.floor_import --target 50000

`floor_scene.write_obj` writes the floor (Y up, one `o` and one material per
object, lamps' emission as Ke); `import_floor` empties the file, runs
`bpy.ops.wm.obj_import` and makes every material purely diffuse (the
importer's specular layer is not part of the radiosity model, see
user_scenes.make_diffuse; base and emission colours are kept as imported);
`compare` reads the scene back through the add-on's exporter
(operators/bridge/export.py `export_scene`) and measures how far its arrays
are from the direct build: face count, total and per-object area,
emitted power and reflectance per object.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import bpy
import numpy as np

from interleaved_radiosity.operators.bridge.export import export_scene

from .floor_scene import Floor, face_areas, furnished_floor, write_obj
from .user_scenes import Scene, _empty_file, make_diffuse


def import_floor(floor: Floor, workdir: str = "benchmarks/out", name: str = "floor") -> dict:
    """Write `floor` as OBJ into `workdir` and import it into an empty file; seconds per stage."""
    _empty_file()
    t = time.perf_counter()
    path = write_obj(floor, os.path.join(workdir, f"{name}.obj"))
    t_write = time.perf_counter() - t
    t = time.perf_counter()
    bpy.ops.wm.obj_import(filepath=path, use_split_objects=True, use_split_groups=False)
    t_import = time.perf_counter() - t
    for mat in bpy.data.materials:
        make_diffuse(mat)
    bpy.context.view_layer.update()
    return {"path": path, "write_seconds": t_write, "import_seconds": t_import,
            "imported_meshes": sum(o.type == "MESH" for o in bpy.context.scene.objects)}


def compare(floor: Floor, export) -> dict:
    """Differences between the exporter's arrays (`export`: an export.Export) and the direct build."""
    a, b = floor.arrays, export.arrays
    fa, fb = face_areas(a), face_areas(b)
    names = {n: k for k, n in enumerate(floor.object_names)}
    # per object of the export: its faces (ObjectMap) and the direct build's object
    ob_b = np.full(b.n_faces, -1)
    missing = []
    for om in export.objects:
        k = names.get(om.name)
        if k is None:
            missing.append(om.name)
        else:
            ob_b[om.face_start:om.face_start + om.face_count] = k
    O = len(floor.object_names)
    area_a = np.bincount(floor.face_object, weights=fa, minlength=O)
    ok = ob_b >= 0
    area_b = np.bincount(ob_b[ok], weights=fb[ok], minlength=O)
    faces_b = np.bincount(ob_b[ok], minlength=O)
    faces_a = np.bincount(floor.face_object, minlength=O)
    rho_b = np.zeros((O, 3))
    rho_b[ob_b[ok]] = b.face_reflectance[ok]          # one material per object
    power_a = (a.face_emission * fa[:, None]).sum(0)
    power_b = (b.face_emission * fb[:, None]).sum(0)
    return {
        "faces": [int(a.n_faces), int(b.n_faces)],
        "triangles": [int(len(a.triangles)), int(len(b.triangles))],
        "objects": [O, len(export.objects)],
        "objects_missing": missing,
        "objects_with_other_face_count": int((faces_a != faces_b).sum()),
        "area": [float(fa.sum()), float(fb.sum())],
        "area_rel": float(abs(fb.sum() / fa.sum() - 1)),
        "object_area_rel_max": float(np.max(np.abs(area_b / area_a - 1))),
        "power": [power_a.tolist(), power_b.tolist()],
        "power_rel_max": float(np.max(np.abs(power_b / power_a - 1))),
        "reflectance_abs_max": float(np.abs(rho_b - floor.object_colour).max()),
        "emitting_faces": [int((a.face_emission.max(1) > 0).sum()), int((b.face_emission.max(1) > 0).sum())],
        "two_sided_faces": [int(np.count_nonzero(a.face_two_sided)), int(np.count_nonzero(b.face_two_sided))],
        "warnings": list(export.warnings),
    }


def imported_floor(target: int = 2000, workdir: str = "benchmarks/out", dim: float = 1.0) -> Scene:
    """The furnished floor of about `target` faces, written as OBJ and imported, as a
    run_truth scene: every imported mesh in name order, the lamps as its emitters.
    At 2,000 faces (2 x 2 rooms, 84 objects) the objects are a few faces each: the
    corners the bake writes are then far from the element means, which is what
    run_truth's per-corner comparison with Cycles measures here. `dim` scales every
    reflectance: at 0.1 the light is nearly all direct (the bounces a few per
    cent of it), which parts the lamps' direct light from the interreflection."""
    floor = furnished_floor(target)
    if dim != 1.0:
        floor.object_colour = floor.object_colour * dim
    os.makedirs(workdir, exist_ok=True)
    import_floor(floor, workdir, name=f"floor{target}")
    objs = sorted((o for o in bpy.context.scene.objects if o.type == "MESH"), key=lambda o: o.name)
    lit = {n for n, s in zip(floor.object_names, floor.object_strength) if s > 0}
    return Scene(f"imported_floor{target}" + ("" if dim == 1.0 else f"_dim{dim:g}"), objs, {o.name for o in objs if o.name in lit},
                 {"target_faces": target, "faces": int(floor.n_faces), "objects": len(objs)})


# run_truth's scenes beyond user_scenes.BUILDERS (not in its default list: a bigger truth)
BUILDERS = {"imported_floor2k": lambda: imported_floor(2000), "imported_floor10k": lambda: imported_floor(10000),
            "imported_floor10k_dim": lambda: imported_floor(10000, dim=0.1)}


def round_trip(target: int, seed: int = 0, workdir: str = "benchmarks/out", **kw) -> tuple[Floor, object, dict]:
    """Build, write, import, export, compare: (floor, export, report with seconds)."""
    t = time.perf_counter()
    floor = furnished_floor(target, seed, **kw)
    build = time.perf_counter() - t
    info = import_floor(floor, workdir, name=f"floor{target}")
    t = time.perf_counter()
    ex = export_scene(bpy.context.evaluated_depsgraph_get())
    info["export_seconds"] = time.perf_counter() - t
    info["build_seconds"] = build
    return floor, ex, {**info, **compare(floor, ex)}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--target", type=int, default=50000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/out")
    args = ap.parse_args(argv)
    _, _, rep = round_trip(args.target, args.seed, args.out)
    rep["warnings"] = rep["warnings"][:10]
    print(json.dumps(rep, indent=1))
    with open(os.path.join(args.out, f"floor_import{args.target}.json"), "w") as f:
        json.dump(rep, f, indent=1)


if __name__ == "__main__":
    main()
