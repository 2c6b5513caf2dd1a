"""The panel (issue 35): sub-panels, units on every number, the cached estimate,
Automatic maps decided by the materials."""
import math
import time

import bpy
import numpy as np
import pytest

from shadow_maps.addon import estimates, map_mode, panel_state, panels, properties
from helpers import RecordingLayout, checker_image, principled_material

#: Float settings that are plain numbers: ratios and multipliers with no unit.
UNITLESS = {"shadow_quality"}
#: Integer settings that are counts (samples, bounces): no unit.
COUNTS = {"supersample", "edge_samples", "indirect_bounces", "last_bake_texels",
          "settings_version"}


def test_sub_panels_hang_under_the_main_panel_closed():
    subs = [c for c in panels.classes if c is not panels.RENDER_PT_shadow_maps]
    assert {c.bl_label for c in subs} == {"Faces", "Maps", "Light", "Indirect", "Farm", "Files"}
    for cls in subs:
        assert cls.bl_parent_id == "RENDER_PT_shadow_maps"
        assert 'DEFAULT_CLOSED' in cls.bl_options
        assert hasattr(bpy.types, cls.__name__)           # registered


def test_every_number_has_a_unit_or_subtype():
    rna = bpy.context.scene.shadow_maps.bl_rna.properties
    for prop in rna:
        if prop.type == 'FLOAT' and prop.array_length == 0 and prop.identifier not in UNITLESS:
            assert prop.subtype != 'NONE' or prop.unit != 'NONE', prop.identifier
        if prop.type == 'INT' and prop.identifier not in COUNTS:
            assert prop.subtype == 'PIXEL', prop.identifier
    assert rna["cluster_angle"].subtype == 'ANGLE' and rna["chart_angle"].subtype == 'ANGLE'
    assert rna["cluster_angle"].default == pytest.approx(math.radians(1.0))
    assert rna["cluster_epsilon"].subtype == 'DISTANCE'
    assert rna["map_mode"].default == 'AUTO'


def test_cluster_angle_in_radians_clusters_as_degrees_in_the_core():
    """A 16-segment cylinder (22.5 degrees between sides): 20 degrees keeps its
    sides apart, 25 joins them, set in radians as the UI stores them."""
    bpy.ops.mesh.primitive_cylinder_add(vertices=16, end_fill_type='NOTHING')
    settings = bpy.context.scene.shadow_maps
    counts = []
    for degrees in (20.0, 25.0):
        settings.cluster_angle = math.radians(degrees)
        assert bpy.ops.shadow_maps.cluster() == {'FINISHED'}
        face = np.empty(16, np.int32)
        bpy.context.object.data.attributes["shadow_map_face"].data.foreach_get("value", face)
        counts.append(len(np.unique(face)))
    assert counts[0] == 16 and counts[1] < 16


def _grid(n):
    """A plane of n x n quads (2 n² triangles), selected and active."""
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=n, y_subdivisions=n, size=10.0)
    return bpy.context.object


def test_the_estimate_is_computed_on_updates_not_on_redraws():
    """The panel reads the figures the refresh stored; an update (a setting changed)
    makes them out of date until the next refresh, which follows 1 / texel²."""
    obj = _grid(40)
    settings = bpy.context.scene.shadow_maps
    settings.texel_size = 0.1
    bpy.context.view_layer.update()
    st = panel_state.refresh(bpy.context)
    assert st.current(bpy.context.scene) and st.n_objects == 1
    first = st.texels
    assert first == estimates.estimate_texels([obj], settings)
    assert 100 ** 2 <= first <= 1.3 * 100 ** 2               # 10 m / 0.1 m squared
    seen = st.updates
    settings.texel_size = 0.2
    assert not st.current(bpy.context.scene)            # the settings' key changed
    obj.location.x += 1.0
    bpy.context.view_layer.update()                     # depsgraph_update_post
    assert st.updates > seen
    log = []
    fake = type("Panel", (), {})()
    fake.layout = RecordingLayout(log)
    panels.RENDER_PT_shadow_maps.draw(fake, bpy.context)  # draws "Estimating..."
    assert st.texels == first                            # the draw computed nothing
    panel_state.refresh(bpy.context)
    assert st.current(bpy.context.scene)
    assert st.texels == pytest.approx(first / 4, rel=0.05)


def test_panel_draw_on_a_big_scene_reads_the_cache_in_under_5_ms():
    """About 100k triangles: the refresh reads them (tens of ms), a redraw not."""
    _grid(224)                                            # 100,352 triangles
    bpy.context.scene.shadow_maps.objects = 'ALL'
    bpy.context.view_layer.update()
    st = panel_state.refresh(bpy.context)
    fake = type("Panel", (), {})()
    times = []
    for _ in range(20):
        fake.layout = RecordingLayout([])
        t0 = time.perf_counter()
        for cls in panels.classes:
            cls.draw(fake, bpy.context)
        times.append(time.perf_counter() - t0)
    print(f"\nrefresh {st.refresh_ms:.1f} ms, draw {1000 * np.median(times):.3f} ms")
    assert st.current(bpy.context.scene) and st.texels > 0
    assert np.median(times) < 0.005


def test_automatic_maps_follow_the_materials():
    """Constant colours: radiance maps (exact); an image or a procedural texture on
    the colour: lighting maps; an explicit choice is kept."""
    settings = bpy.context.scene.shadow_maps
    bpy.ops.mesh.primitive_plane_add()
    plain = bpy.context.object
    plain.data.materials.append(principled_material("Plain", base=(0.5, 0.4, 0.3)))
    assert map_mode.resolve(settings, [plain]) == 'RADIANCE'
    bpy.ops.mesh.primitive_plane_add(location=(3, 0, 0))
    textured = bpy.context.object
    textured.data.materials.append(principled_material("Checker", image=checker_image(64, 8)))
    assert map_mode.resolve(settings, [plain, textured]) == 'LIGHTING'
    bpy.ops.mesh.primitive_plane_add(location=(6, 0, 0))
    noisy = bpy.context.object
    material = principled_material("Noise")
    tree = material.node_tree
    noise = tree.nodes.new("ShaderNodeTexNoise")
    bsdf = next(n for n in tree.nodes if n.type == 'BSDF_PRINCIPLED')
    tree.links.new(noise.outputs["Color"], bsdf.inputs["Base Color"])
    noisy.data.materials.append(material)
    assert map_mode.resolve(settings, [noisy]) == 'LIGHTING'
    settings.map_mode = 'RADIANCE'
    assert map_mode.resolve(settings, [textured]) == 'RADIANCE'
    assert properties is not None


def test_angles_of_older_files_are_read_as_degrees(tmp_path):
    """A file of an earlier version stored Cluster Angle 20 and Chart Angle 45 as
    degrees: loaded, they are 20° and 45° in radians; saved and loaded again by this
    version they stay so (not converted twice); unset angles keep their defaults."""
    from shadow_maps.addon import versioning
    settings = bpy.context.scene.shadow_maps
    settings["cluster_angle"], settings["chart_angle"] = 20.0, 45.0   # as stored before
    settings.settings_version = 0
    assert versioning.upgrade(bpy.context.scene)
    assert settings.cluster_angle == pytest.approx(math.radians(20.0), rel=1e-6)
    assert settings.chart_angle == pytest.approx(math.radians(45.0), rel=1e-6)
    path = str(tmp_path / "new.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    settings = bpy.context.scene.shadow_maps
    assert settings.settings_version == versioning.VERSION
    assert settings.cluster_angle == pytest.approx(math.radians(20.0), rel=1e-6)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    assert bpy.context.scene.shadow_maps.cluster_angle == pytest.approx(math.radians(1.0))
