"""HTF/HPF import and export through the real operators."""
import numpy as np
import pytest

import bpy

from shadow_maps.addon import htf_io, scene_io
from shadow_maps.core import htf


def import_file(path):
    bpy.ops.import_scene.htf(filepath=str(path))
    return bpy.context.view_layer.objects.active


def face_groups_equal(a, b):
    """True when two face labellings group the polygons identically."""
    a, b = np.asarray(a), np.asarray(b)
    pairs = np.unique(np.stack([a, b], axis=1), axis=0)
    return len(pairs) == len(np.unique(a)) == len(np.unique(b))


def test_operators_menus_and_file_handler_are_registered():
    assert bpy.ops.import_scene.htf.idname() == "IMPORT_SCENE_OT_htf"
    assert bpy.ops.export_scene.htf.idname() == "EXPORT_SCENE_OT_htf"
    assert hasattr(bpy.types, "SHADOW_MAPS_FH_htf")
    assert bpy.types.SHADOW_MAPS_FH_htf.bl_file_extensions == ".htf;.hpf"
    draw_funcs = [f.__name__ for f in bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()]
    assert "menu_import" in draw_funcs
    draw_funcs = [f.__name__ for f in bpy.types.TOPBAR_MT_file_export._dyn_ui_initialize()]
    assert "menu_export" in draw_funcs
    assert bpy.context.scene.shadow_maps.texel_size > 0


def test_report_cube_imports_as_six_faces_of_two_triangles(cube_htf):
    obj = import_file(cube_htf)
    mesh = obj.data
    assert (len(mesh.vertices), len(mesh.polygons)) == (8, 12)
    faces = scene_io.face_attribute(mesh)
    assert sorted(np.bincount(faces).tolist()) == [2] * 6
    assert [m["htf_material_index"] for m in mesh.materials] == [1, 2, 3, 4, 5, 6]
    assert [m.name for m in mesh.materials][:2] == ["HTF material 1", "HTF material 2"]
    slots = np.array([p.material_index for p in mesh.polygons])
    # every polygon of one face has that face's material
    for f in range(6):
        assert len(set(slots[faces == f])) == 1
    assert np.all(scene_io.point_colors(mesh) == 0.0)
    points, _, _, _ = scene_io.mesh_arrays(mesh)
    assert np.array_equal(np.abs(points), np.ones((8, 3)))


@pytest.mark.parametrize("text, where", [
    ("8 12\n0 0 0\n", ":3"),                 # truncated: the missing line
    ("", ""),                                # empty
    ("3 1\n0 0 0\n1 0 0\n0 1 0\n0 0 0\n0 0 0\n0 0 0\n1 1\n0 1 7\n", ":9"),  # index out of range
])
def test_failed_import_adds_nothing_and_names_the_file(tmp_path, text, where):
    path = tmp_path / "broken.htf"
    path.write_text(text)
    counts = (len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.materials))
    with pytest.raises(RuntimeError) as info:
        bpy.ops.import_scene.htf(filepath=str(path))
    assert "broken.htf" + where in str(info.value)
    assert (len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.materials)) == counts


def build_mixed_object():
    """A quad + triangle mesh with two materials, faces, radiosities, a transform."""
    mesh = bpy.data.meshes.new("mixed")
    verts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0.5], [2, 1, 0.25]],
                     dtype=np.float64)
    polys = [[0, 1, 2, 3], [1, 4, 5, 2], [2, 5, 3]]
    mesh.from_pydata(verts.tolist(), [], polys)
    for name, number in (("red", 7), ("blue", 3)):
        mat = bpy.data.materials.new(name)
        mat["htf_material_index"] = number
        mesh.materials.append(mat)
    mesh.polygons.foreach_set("material_index", np.array([0, 1, 1], dtype=np.int32))
    faces = mesh.attributes.new("shadow_map_face", 'INT', 'FACE')
    faces.data.foreach_set("value", np.array([5, 5, 9], dtype=np.int32))
    colors = mesh.color_attributes.new("radiosity", 'FLOAT_COLOR', 'POINT')
    rgba = np.linspace(0.0, 1.0, 24, dtype=np.float32).reshape(6, 4)
    rgba[:, 3] = 1.0
    colors.data.foreach_set("color", rgba.ravel())
    obj = bpy.data.objects.new("mixed", mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = (0.5, -2.0, 3.0)
    obj.rotation_euler = (0.3, 0.2, 0.1)
    obj.scale = (1.0, 2.0, -1.0)   # negative scale: winding must be kept outward
    bpy.context.view_layer.update()
    return obj, rgba[:, :3]


def test_export_import_round_trip_is_exact(tmp_path):
    obj, rgb = build_mixed_object()
    world = np.array(obj.matrix_world)
    points, offsets, indices, _ = scene_io.mesh_arrays(obj.data, obj.matrix_world)
    bpy.ops.export_scene.htf(filepath=str(tmp_path / "mixed.htf"))
    # quads present: HPF is written instead of HTF
    out = tmp_path / "mixed.hpf"
    assert out.is_file() and not (tmp_path / "mixed.htf").exists()
    soup = htf.load(out)
    # face 5 holds two materials: split into one HTF face per material
    assert soup.n_faces == 3 and sorted(soup.face_material.tolist()) == [3, 3, 7]

    bpy.data.objects.remove(obj)
    imported = import_file(out)
    p2, o2, i2, _ = scene_io.mesh_arrays(imported.data)
    assert np.array_equal(p2.astype(np.float32), points.astype(np.float32))
    # same polygons (as vertex tuples), in grouped order
    def polys(o, i):
        return sorted(tuple(i[o[k]:o[k + 1]].tolist()) for k in range(len(o) - 1))
    assert polys(o2, i2) == polys(offsets, indices)
    assert np.allclose(scene_io.point_colors(imported.data), rgb, rtol=0, atol=0)
    numbers = [m["htf_material_index"] for m in imported.data.materials]
    assert sorted(numbers) == [3, 7]
    # winding after a negative-scale export still matches the world-space normals
    n_world = np.cross(points[indices[1]] - points[indices[0]], points[indices[2]] - points[indices[0]])
    first = tuple(indices[offsets[0]:offsets[1]].tolist())
    k = [tuple(i2[o2[j]:o2[j + 1]].tolist()) for j in range(3)].index(first)
    n_back = np.cross(p2[i2[o2[k] + 1]] - p2[i2[o2[k]]], p2[i2[o2[k] + 2]] - p2[i2[o2[k]]])
    assert np.dot(n_world, n_back) > 0
    assert np.linalg.det(world[:3, :3]) < 0


def test_export_triangulated_writes_htf_and_reimports(tmp_path, cube_htf):
    obj = import_file(cube_htf)
    bpy.ops.export_scene.htf(filepath=str(tmp_path / "cube_out.htf"), triangulate=True)
    original, again = htf.load(cube_htf), htf.load(tmp_path / "cube_out.htf")
    assert again.is_triangles
    assert np.array_equal(again.points, original.points)
    assert face_groups_equal(original.poly_face, again.poly_face)
    assert sorted(again.face_material.tolist()) == sorted(original.face_material.tolist())
    assert np.array_equal(np.sort(again.triangles(), axis=None),
                          np.sort(original.triangles(), axis=None))


def test_export_without_mesh_objects_is_refused():
    assert not bpy.ops.export_scene.htf.poll()


@pytest.mark.parametrize("value", ["seven", 1.5, -1, 3e9, float("nan")])
def test_export_refuses_a_bad_material_number_naming_the_material(tmp_path, cube_htf, value):
    """A material's ``htf_material_index`` edited by hand to something that is not a
    whole number in the format's range: one line naming the material, nothing written."""
    obj = import_file(cube_htf)
    mat = obj.material_slots[0].material
    mat[htf_io.MATERIAL_INDEX_KEY] = value
    out = tmp_path / "out.htf"
    with pytest.raises(RuntimeError) as info:
        bpy.ops.export_scene.htf(filepath=str(out), triangulate=True)
    message = str(info.value).strip()
    assert f"material '{mat.name}'" in message and htf_io.MATERIAL_INDEX_KEY in message
    assert len(message.splitlines()) == 1 and "Traceback" not in message, message
    assert not out.exists()


# ------------------------------------------------------------ hostile input (issue 17)

KINDS = ("objects", "meshes", "materials", "images")


def data_counts():
    return {k: len(getattr(bpy.data, k)) for k in KINDS}


def triangles_file(n_tris, materials, points=None, radiosity=None):
    """HTF text: n_tris triangles (0, 1, k + 2), one face each with materials[k]."""
    pts = points if points is not None else [(k % 7, k // 7, k % 3) for k in range(n_tris + 2)]
    rad = radiosity if radiosity is not None else [(0, 0, 0)] * len(pts)
    out = [f"{len(pts)} {n_tris}"] + [" ".join(map(str, p)) for p in pts]
    out += [" ".join(map(str, r)) for r in rad] + [str(n_tris)]
    for k in range(n_tris):
        out += [f"1 {materials[k]}", f"0 1 {k + 2}"]
    return "\n".join(out) + "\n"


def import_fails(paths, where):
    """Run the import of `paths`; assert one-line error containing `where`, nothing left."""
    before = data_counts()
    kwargs = (dict(directory=str(paths[0].parent), files=[{"name": p.name} for p in paths])
              if len(paths) > 1 else dict(filepath=str(paths[0])))
    with pytest.raises(RuntimeError) as info:
        bpy.ops.import_scene.htf(**kwargs)
    message = str(info.value).strip()
    assert where in message, message
    assert len(message.splitlines()) == 1 and "Traceback" not in message, message
    assert data_counts() == before
    return message


def test_too_many_materials_are_refused_before_anything_is_created(tmp_path):
    """Item 1: 32,768 distinct material indices aborted Blender (newmatar)."""
    n = htf_io.MAX_MATERIALS + 1
    path = tmp_path / "many.htf"
    path.write_text(triangles_file(n, list(range(n))))
    face_line = 1 + 2 * (n + 2) + 1 + 2 * (n - 1) + 1          # the 32,768th face header
    msg = import_fails([path], f"many.htf:{face_line}: ")
    assert f"at most {htf_io.MAX_MATERIALS} materials" in msg
    # the limit itself is accepted by the check (importing it takes seconds)
    ok = htf.loads(triangles_file(n - 1, list(range(n - 1))), "ok.htf")
    assert htf_io.soup_problems(ok) == []


def test_polygons_on_the_same_vertices_are_refused_at_once(tmp_path):
    """Item 1: 32,767 polygons on one vertex triple with distinct materials never finished."""
    n = htf_io.MAX_MATERIALS
    text = [f"3 {n}", "0 0 0", "1 0 0", "0 1 0"] + ["0 0 0"] * 3 + [str(n)]
    for k in range(n):
        text += [f"1 {k}", "0 1 2" if k % 2 else "2 0 1"]
    path = tmp_path / "same.htf"
    path.write_text("\n".join(text) + "\n")
    msg = import_fails([path], "same.htf:12: ")
    assert "polygon 1 has the same vertices as polygon 0" in msg


@pytest.mark.parametrize("number", [2 ** 31, 2 ** 63 - 1])
def test_material_index_beyond_int32_is_refused_alone_and_with_a_good_file(
        tmp_path, cube_htf, number):
    """Item 2: OverflowError traceback, the material (and a good file's data) left."""
    path = tmp_path / "big.htf"
    path.write_text(triangles_file(2, [5, number]))
    msg = import_fails([path], "big.htf:13: ")
    assert f"material index {number} of face 1 is larger than Blender can store" in msg
    good = tmp_path / "a_good.htf"
    good.write_bytes(cube_htf.read_bytes())
    import_fails([good, path], "big.htf:13: ")


def test_invalid_mesh_file_with_a_good_one_leaves_nothing_and_names_the_line(
        tmp_path, cube_htf):
    """Item 3: 'duplicate_tri' left the good file's material; the message named no line."""
    good = tmp_path / "a_good.htf"
    good.write_bytes(cube_htf.read_bytes())
    dup = tmp_path / "duplicate_tri.htf"
    dup.write_text("3 2\n0 0 0\n1 0 0\n0 1 0\n0 0 0\n0 0 0\n0 0 0\n2 0\n0 1 2\n1 2 0\n")
    msg = import_fails([good, dup], "duplicate_tri.htf:10: ")
    assert "polygon 1 has the same vertices as polygon 0" in msg


@pytest.mark.parametrize("where, line", [("point", 3), ("radiosity", 6)])
@pytest.mark.parametrize("value", ["1e300", "-3.5e38", "1e39"])
def test_values_beyond_float32_are_refused(tmp_path, where, line, value):
    """Item 4: a coordinate of 1e300 imported as (0, 0, 0), a radiosity as inf."""
    pts = [(0, 0, 0), (1, 0, 0), (0, 1, 0)]
    rad = [(0, 0, 0)] * 3
    (pts if where == "point" else rad)[1] = (1, value, 0)
    path = tmp_path / "huge.htf"
    path.write_text(triangles_file(1, [0], points=pts, radiosity=rad))
    msg = import_fails([path], f"huge.htf:{line}: ")
    assert "do not fit Blender's 32-bit floats" in msg


def test_float32_limit_itself_imports(tmp_path):
    top = float(np.finfo(np.float32).max)
    path = tmp_path / "edge.htf"
    path.write_text(triangles_file(1, [0], points=[(0, 0, 0), (top, 0, 0), (0, -top, 0)],
                                   radiosity=[(top, 0, 0)] * 3))
    obj = import_file(path)
    points, _, _, _ = scene_io.mesh_arrays(obj.data)
    assert points[1, 0] == np.float32(top) and points[2, 1] == -np.float32(top)
    assert np.isfinite(scene_io.point_colors(obj.data)).all()


def test_one_clean_up_removes_everything_whatever_the_exception():
    """Item 2: clean-up ran only on ValueError; now any exception, any datablock kind."""
    before = data_counts()
    with pytest.raises(KeyError):
        with htf_io.removing_new_data():
            mesh = bpy.data.meshes.new("m")
            obj = bpy.data.objects.new("o", mesh)
            bpy.context.scene.collection.objects.link(obj)
            mesh.materials.append(bpy.data.materials.new("mat"))
            bpy.data.images.new("img", 4, 4)
            raise KeyError("boom")
    assert data_counts() == before
    with htf_io.removing_new_data():                  # no exception: kept
        bpy.data.materials.new("kept")
    assert len(bpy.data.materials) == before["materials"] + 1


def test_largest_material_index_imports(tmp_path):
    path = tmp_path / "top.htf"
    path.write_text(triangles_file(2, [0, htf_io.MAX_MATERIAL_INDEX]))
    obj = import_file(path)
    assert [m["htf_material_index"] for m in obj.data.materials] == [0, 2 ** 31 - 1]
