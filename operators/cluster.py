"""Cluster polygons into faces (the report's ``htfclust``)."""

import math

import bpy
from bpy.props import BoolProperty, FloatProperty

from ..addon import bake_checks, scene_io
from ..core import cluster


class SHADOW_MAPS_OT_cluster(bpy.types.Operator):
    """Group neighbouring polygons of similar orientation into faces (one map per face)"""

    bl_idname = "shadow_maps.cluster"
    bl_label = "Cluster Faces"
    bl_options = {'REGISTER', 'UNDO'}

    angle: FloatProperty(name="Angle", description="Largest normal difference inside a "
                         "face, in degrees (htfclust -w); negative uses the scene setting",
                         default=-1.0, min=-1.0, max=89.0)
    epsilon: FloatProperty(name="Weld Distance", description="Vertices closer than this are "
                           "shared (htfclust -e); negative uses the scene setting",
                           default=-1.0, min=-1.0, subtype='DISTANCE', unit='LENGTH')
    show: BoolProperty(name="Show Clusters", description="Paint each face a random colour",
                       default=False)

    @classmethod
    def poll(cls, context):
        problem = scene_io.targets_problem(context)
        if problem:
            cls.poll_message_set(problem)
            return False
        return True

    def invoke(self, context, event):
        self.show = context.scene.shadow_maps.show_clusters
        return self.execute(context)

    def execute(self, context):
        settings = context.scene.shadow_maps
        angle = math.degrees(settings.cluster_angle) if self.angle < 0 else self.angle
        epsilon = settings.cluster_epsilon if self.epsilon < 0 else self.epsilon
        objects = scene_io.target_objects(context, settings.objects)
        show = self.show or settings.show_clusters
        if not settings_usable(self, settings, objects):
            return {'CANCELLED'}
        faces, degenerate = cluster_objects(objects, settings, angle, epsilon, show)
        for obj, count in degenerate.items():
            self.report({'WARNING'}, f"'{obj}': {count} degenerate (zero-area) polygons "
                        "joined a neighbouring face")
        if self.show or settings.show_clusters:
            show_attribute_colors(context)
        self.report({'INFO'}, f"{faces} faces on {len(objects)} object(s)")
        return {'FINISHED'}


def settings_usable(operator, settings, objects):
    """False, with the reason reported as an error, when the settings or the objects
    hold values no clustering or layout can use (NaN settings, NaN coordinates)."""
    try:
        bake_checks.check_settings(settings, objects)
    except bake_checks.BakeError as error:
        operator.report({'ERROR'}, str(error))
        return False
    return True


def cluster_objects(objects, settings, angle=None, epsilon=None, show=False):
    """Write ``shadow_map_face`` on each object (``angle`` in degrees, default the
    scene's). Returns (faces, {name: degenerate count})."""
    angle = math.degrees(settings.cluster_angle) if angle is None else angle
    epsilon = settings.cluster_epsilon if epsilon is None else epsilon
    faces, degenerate = 0, {}
    for obj in objects:
        points, offsets, indices, material = scene_io.mesh_arrays(obj.data, obj.matrix_world)
        result = cluster.cluster_polygons(points, offsets, indices, angle, epsilon,
                                          materials=material,
                                          keep_materials=settings.keep_materials)
        scene_io.write_face_attribute(obj.data, result.face)
        if show:
            scene_io.write_cluster_colors(obj.data, result.face)
        obj.data.update()
        faces += result.n_faces
        if len(result.degenerate):
            degenerate[obj.name] = len(result.degenerate)
    return faces, degenerate


def show_attribute_colors(context):
    """Switch the solid shading of the screen's 3D views to attribute colours."""
    screen = context.screen
    for area in (screen.areas if screen else ()):
        if area.type == 'VIEW_3D':
            for space in area.spaces:
                if space.type == 'VIEW_3D':
                    space.shading.color_type = 'VERTEX'


classes = (SHADOW_MAPS_OT_cluster,)
