"""What a bake's preview changes on its objects, recorded to put back exactly
(:class:`Snapshot`: the rollback of ``BakeSession.preview``)."""

import bpy
import numpy as np

from . import display_mesh, mesh_layout, results, scene_io


class Snapshot:
    """What a bake's preview changes on its objects, to put back exactly.

    Kept: the face attribute, the ``ShadowMap`` UV map (and the active UV map), the
    layout record, the hook record (image, material, shown or not), the display
    helper (objects whose modifiers change the topology; the preview makes a new
    one, removed again); the previous bake's material, image and helper get a fake
    user meanwhile so that previews cannot drop them.
    """

    def __init__(self, objects):
        self.objects = list(objects)
        self.entries = []
        self.fake = []
        for obj in self.objects:
            mesh = obj.data if obj.type == 'MESH' else None     # curves, texts: helper only
            attribute = mesh.attributes.get(scene_io.FACE_ATTRIBUTE) if mesh else None
            face = None
            if attribute is not None:
                face = np.empty(len(attribute.data), np.int32)
                attribute.data.foreach_get("value", face)
            layer = mesh.uv_layers.get(scene_io.UV_MAP) if mesh else None
            uv = None
            if layer is not None:
                uv = np.empty(len(layer.data) * 2, np.float32)
                layer.data.foreach_get("uv", uv)
            layer = mesh.uv_layers.get(scene_io.BACK_UV_MAP) if mesh else None
            back_uv = None
            if layer is not None:
                back_uv = np.empty(len(layer.data) * 2, np.float32)
                layer.data.foreach_get("uv", back_uv)
            record = obj.get(results.HOOK_KEY)
            hook = None
            if record is not None:
                hook = (record.get("image"), record.get("material"), int(record.get("baked", 0)),
                        record.get("mode"), bool(record.get("specular", 0)))
                for block in [hook[0]] + results.shown_materials(record):
                    if block is not None:
                        self.fake.append((block, block.use_fake_user))
                        block.use_fake_user = True
            helper = display_mesh.helper_of(obj)
            if helper is not None:
                self.fake.append((helper, helper.use_fake_user))
                helper.use_fake_user = True
            self.entries.append(dict(face=face, uv=uv, back_uv=back_uv,
                                     uv_active=mesh.uv_layers.active_index if mesh else -1,
                                     layout=mesh.get(mesh_layout.LAYOUT_KEY) if mesh else None,
                                     hook=hook,
                                     helper=helper))

    def release(self):
        """The bake is final: previous images/materials lose their fake users and go
        when unused."""
        for block, flag in self.fake:
            if results.alive(block):
                block.use_fake_user = flag
        for block, _ in self.fake:
            if results.alive(block) and isinstance(block, bpy.types.Material):
                results.drop_if_unused(block)
        self.fake = []

    def restore(self):
        for obj, entry in zip(self.objects, self.entries):
            mesh = obj.data if obj.type == 'MESH' else None
            current, helper = display_mesh.helper_of(obj), entry["helper"]
            if current is not None and current != helper:     # the preview's own
                display_mesh.detach(obj)
                display_mesh.remove_helper(current)
            if helper is None:
                display_mesh.detach(obj)
                obj.pop(display_mesh.DISPLAY_KEY, None)
            else:
                obj[display_mesh.DISPLAY_KEY] = helper
            hook = entry["hook"]
            current = obj.get(results.HOOK_KEY)
            preview_materials = results.shown_materials(current)
            if hook is None:
                results.restore(obj)
                if current is not None:
                    del obj[results.HOOK_KEY]
            elif hook[2]:
                results.hook_up(obj, hook[0], mode=hook[3], specular=hook[4])
            else:
                results.restore(obj)
                current = obj[results.HOOK_KEY]
                current["image"] = hook[0]
                if hook[1] is not None:
                    current["material"] = hook[1]
                elif "material" in current:
                    del current["material"]
                if hook[3] is not None:
                    current["mode"], current["specular"] = hook[3], int(hook[4])
            for material in preview_materials:    # hook_up may have dropped them already
                if results.alive(material):
                    results.drop_if_unused(material)
            if mesh is not None:
                self._restore_mesh(mesh, entry)
        for block, flag in self.fake:
            if results.alive(block):
                block.use_fake_user = flag
        self.fake = []
        display_mesh.drop_group_if_unused()

    @staticmethod
    def _restore_mesh(mesh, entry):
        attribute = mesh.attributes.get(scene_io.FACE_ATTRIBUTE)
        if entry["face"] is None:
            if attribute is not None:
                mesh.attributes.remove(attribute)
        else:
            scene_io.write_face_attribute(mesh, entry["face"])
        layer = mesh.uv_layers.get(scene_io.UV_MAP)
        if entry["uv"] is None:
            if layer is not None:
                mesh.uv_layers.remove(layer)
        else:
            scene_io.write_uv_map(mesh, entry["uv"].reshape(-1, 2))
        layer = mesh.uv_layers.get(scene_io.BACK_UV_MAP)
        if entry["back_uv"] is None:
            if layer is not None:
                mesh.uv_layers.remove(layer)
        else:
            scene_io.write_uv_map(mesh, entry["back_uv"].reshape(-1, 2), scene_io.BACK_UV_MAP)
        if 0 <= entry["uv_active"] < len(mesh.uv_layers):
            mesh.uv_layers.active_index = entry["uv_active"]
        if entry["layout"] is None:
            mesh.pop(mesh_layout.LAYOUT_KEY, None)
        else:
            mesh[mesh_layout.LAYOUT_KEY] = entry["layout"]
        mesh.update()
