"""File > Import / Export of the report's HTF (triangles) and HPF (polygons) files."""

import os

import bpy
from bpy.props import BoolProperty, CollectionProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ..addon import htf_io
from ..core import htf


def one_line(path, error):
    """A one-line report of an import error: HTFError as is, others with the path."""
    if isinstance(error, htf.HTFError):
        text = str(error)
    elif isinstance(error, OSError) and error.strerror:
        text = f"{error.filename or path}: {error.strerror}"
    else:
        text = f"{path}: {type(error).__name__}: {error}"
    return text.splitlines()[0] if text.strip() else f"{path}: import failed"


class SHADOW_MAPS_OT_import_htf(bpy.types.Operator, ImportHelper):
    """Import an HTF/HPF scene as one mesh object (faces, materials, radiosities)"""

    bl_idname = "import_scene.htf"
    bl_label = "Import HTF/HPF"
    bl_options = {'REGISTER', 'UNDO', 'PRESET'}

    filename_ext = ".htf"
    filter_glob: StringProperty(default="*.htf;*.hpf", options={'HIDDEN'})
    files: CollectionProperty(type=bpy.types.OperatorFileListElement,
                              options={'HIDDEN', 'SKIP_SAVE'})
    directory: StringProperty(subtype='DIR_PATH', options={'HIDDEN', 'SKIP_SAVE'})

    def paths(self):
        if self.files and self.directory:
            return [os.path.join(self.directory, f.name) for f in self.files if f.name]
        return [self.filepath]

    def execute(self, context):
        paths = self.paths()
        # Read and check everything first: a bad file adds nothing to the scene.
        soups = []
        path = paths[0]
        try:
            for path in paths:
                soup = htf.load(path)
                htf_io.check_importable(soup, path)
                soups.append((path, soup))
        except Exception as error:
            self.report({'ERROR'}, one_line(path, error))
            return {'CANCELLED'}

        collection = context.collection or context.scene.collection
        created = []
        try:
            with htf_io.removing_new_data():      # one clean-up, whatever fails
                for path, soup in soups:
                    name = os.path.splitext(os.path.basename(path))[0]
                    created.append(htf_io.soup_to_object(soup, name, collection,
                                                           filename=path, check=False))
        except Exception as error:
            self.report({'ERROR'}, one_line(path, error))
            return {'CANCELLED'}

        if context.view_layer is not None:
            for obj in context.view_layer.objects.selected:
                obj.select_set(False)
            for obj in created:
                obj.select_set(True)
            context.view_layer.objects.active = created[-1]
        total = sum(len(soup.poly_face) for _, soup in soups)
        self.report({'INFO'}, f"Imported {len(created)} object(s), {total} polygons")
        return {'FINISHED'}


class SHADOW_MAPS_OT_export_htf(bpy.types.Operator, ExportHelper):
    """Export mesh objects in world space as HTF (all triangles) or HPF (polygons)"""

    bl_idname = "export_scene.htf"
    bl_label = "Export HTF/HPF"
    bl_options = {'REGISTER', 'PRESET'}

    filename_ext = ".htf"
    filter_glob: StringProperty(default="*.htf;*.hpf", options={'HIDDEN'})
    use_selection: BoolProperty(name="Selected Only", description="Export only the "
                                "selected mesh objects", default=False)
    triangulate: BoolProperty(name="Triangulate", description="Split polygons into "
                              "triangles so that the file is HTF", default=False)

    @classmethod
    def poll(cls, context):
        if not any(o.type == 'MESH' for o in context.scene.objects):
            cls.poll_message_set("The scene has no mesh object to export")
            return False
        return True

    def execute(self, context):
        candidates = context.selected_objects if self.use_selection else context.scene.objects
        objects = [o for o in candidates if o.type == 'MESH']
        if not objects:
            self.report({'ERROR'}, "No mesh object to export"
                        + (" (nothing selected)" if self.use_selection else ""))
            return {'CANCELLED'}
        try:
            soup = htf_io.objects_to_soup(objects, context.evaluated_depsgraph_get(),
                                            triangulate=self.triangulate)
        except ValueError as error:
            self.report({'ERROR'}, f"Export: {error}")
            return {'CANCELLED'}
        fmt = "htf" if soup.is_triangles else "hpf"
        path = self.filepath
        root, ext = os.path.splitext(path)
        if ext.lower() != "." + fmt:
            path = root + "." + fmt
        try:
            htf.dump(soup, path, fmt=fmt)
        except (OSError, htf.HTFError) as error:
            self.report({'ERROR'}, f"{path}: {error}")
            return {'CANCELLED'}
        self.report({'INFO'}, f"Wrote {fmt.upper()} {path}: {soup.n_points} points, "
                    f"{soup.n_polygons} polygons, {soup.n_faces} faces")
        return {'FINISHED'}


class SHADOW_MAPS_FH_htf(bpy.types.FileHandler):
    """Drop an .htf / .hpf file on the 3D viewport to import it."""

    bl_idname = "SHADOW_MAPS_FH_htf"
    bl_label = "HTF/HPF scene"
    bl_import_operator = "import_scene.htf"
    bl_export_operator = "export_scene.htf"
    bl_file_extensions = ".htf;.hpf"

    @classmethod
    def poll_drop(cls, context):
        return context.area is not None and context.area.type == 'VIEW_3D'


def menu_import(self, context):
    self.layout.operator(SHADOW_MAPS_OT_import_htf.bl_idname,
                         text="Shadow Maps HTF/HPF (.htf, .hpf)")


def menu_export(self, context):
    self.layout.operator(SHADOW_MAPS_OT_export_htf.bl_idname,
                         text="Shadow Maps HTF/HPF (.htf, .hpf)")


classes = (SHADOW_MAPS_OT_import_htf, SHADOW_MAPS_OT_export_htf, SHADOW_MAPS_FH_htf)
menus = ((bpy.types.TOPBAR_MT_file_import, menu_import),
         (bpy.types.TOPBAR_MT_file_export, menu_export))
