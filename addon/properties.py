"""Scene and object settings (``scene.shadow_maps``, ``object.shadow_maps``)."""

import math

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       FloatVectorProperty, IntProperty, StringProperty)


class ShadowMapsLightGroup(bpy.types.PropertyGroup):
    """One light group's map set in the display (``name``: Blender's light group;
    '' for the emitters in none).  Animatable: the display's nodes are driven by it."""

    color: FloatVectorProperty(
        name="Colour", description="Tint of this group's baked light in the display",
        size=3, subtype='COLOR', default=(1.0, 1.0, 1.0), min=0.0, soft_max=1.0)
    intensity: FloatProperty(
        name="Intensity", description="Scale of this group's baked light in the display "
        "(0 switches it off; no rebake)", default=1.0, min=0.0, soft_max=10.0)

from .limits import NO_OVERRIDE, bounds


class ShadowMapsSceneSettings(bpy.types.PropertyGroup):
    """Settings of the bake, kept with the scene."""

    cluster_angle: FloatProperty(
        name="Cluster Angle", description="Neighbouring polygons whose normals differ by less "
        "than this join one face (the report's htfclust -w; stored in radians, the core "
        "and the command line take degrees)", default=math.radians(1.0),
        **bounds("cluster_angle"), soft_max=math.radians(45.0), precision=1, step=10,
        subtype='ANGLE', unit='ROTATION')
    cluster_epsilon: FloatProperty(
        name="Weld Distance", description="Vertices closer than this count as shared "
        "(the report's htfclust -e), in the scene's length unit", default=1e-5,
        **bounds("cluster_epsilon"), soft_max=0.01, precision=5, step=0.001, subtype='DISTANCE', unit='LENGTH')
    chart_angle: FloatProperty(
        name="Chart Angle", description="Faces narrower than two texels join a neighbouring "
        "face's map while its polygons stay within this angle of its view: thin strips of "
        "curved objects share maps instead of costing two texel columns each; 0 keeps every "
        "face apart (stored in radians)", default=math.radians(60.0),
        **bounds("chart_angle"), precision=1, subtype='ANGLE', unit='ROTATION')
    keep_materials: BoolProperty(
        name="Keep Materials Apart", description="Polygons of different materials never "
        "share a face", default=False)
    show_clusters: BoolProperty(
        name="Show Clusters", description="Paint each face a random colour in the viewport "
        "(a 'shadow_map_cluster' colour attribute)", default=False)
    texel_size: FloatProperty(
        name="Texel Size", description="Distance between map vertices on the surface, in "
        "metres (the report's htffac -e)", default=0.05, **bounds("texel_size"), soft_min=0.002,
        soft_max=1.0, precision=4, subtype='DISTANCE', unit='LENGTH')
    max_resolution: IntProperty(
        name="Max Map Size", description="Largest map of one face, in texels along a side; "
        "larger faces get coarser texels", default=2048, **bounds("max_resolution"), subtype='PIXEL')
    margin: IntProperty(
        name="Margin", description="Padding texels around each face's map in the atlas",
        default=2, **bounds("margin"), subtype='PIXEL')
    atlas_scope: EnumProperty(
        name="Atlas", description="Which faces share an atlas image",
        items=(('OBJECT', "Per Object", "One atlas (or more) per object"),
               ('SCENE', "Whole Scene", "All objects share the atlas images")),
        default='OBJECT')
    atlas_size: IntProperty(
        name="Atlas Size", description="Largest atlas image side in texels; more pages are "
        "made when the maps do not fit", default=4096, **bounds("atlas_size"), subtype='PIXEL')
    shadow_quality: FloatProperty(
        name="Shadow Quality", description="Scales the number of shadow rays in penumbrae "
        "(fully lit and fully hidden texels are exact at any quality)",
        default=1.0, **bounds("shadow_quality"), soft_max=8.0, precision=2)
    supersample: IntProperty(
        name="Texel Samples", description="Points per texel side: 1 bakes the radiance at "
        "each map vertex; 2 or more average points over the central half of each texel, "
        "as a Cycles bake does (smoother sharp shadows, n² the time)",
        default=1, **bounds("supersample"))
    edge_samples: IntProperty(
        name="Edge Samples", description="Points per texel side where the light jumps "
        "inside a texel (an object standing on a surface, a hard shadow edge): such "
        "texels hold the mean over their footprint, as a Cycles bake does; 1: the "
        "value at the texel's centre everywhere", default=3, **bounds("edge_samples"))
    map_mode: EnumProperty(
        name="Maps", description="What the maps store and how the baked objects show them",
        items=(('AUTO', "Automatic", "Lighting maps when a baked object's material "
                "colour varies over its surface (an image texture or any node feeding the "
                "colour), Radiance maps when every colour is constant; the default"),
               ('RADIANCE', "Radiance", "The light leaving the surface (albedo x light, "
                "emission included), shown by an Emission material: textures finer than a "
                "texel are blurred to it"),
               ('LIGHTING', "Lighting", "The light arriving at the surface (irradiance / pi), "
                "multiplied at display time with the material's own colour at full "
                "resolution: its textures, UVs and nodes kept")),
        default='AUTO')
    live_specular: BoolProperty(
        name="Live Specular", description="Lighting maps: keep the materials' specular, "
        "metallic, coat and sheen lobes live in Eevee (its lights and probes) on top of "
        "the baked diffuse light", default=False)
    directional: BoolProperty(
        name="Directional", description="Lighting maps: also bake the direction the direct "
        "light comes from (an extra image beside each lighting map), so that normal maps "
        "and bump respond to the baked light; indirect, world and emissive-mesh light "
        "stay without a direction", default=False)
    use_world: BoolProperty(
        name="World Light", description="Light from the world (background colour, HDRI, "
        "sky) as Cycles renders it, with shadow rays to the sky; on by default, no effect "
        "with a black world", default=True)
    indirect: BoolProperty(
        name="Indirect Light", description="Let light bounce between surfaces (progressive "
        "refinement radiosity on the maps); off bakes direct light only", default=True)
    indirect_threshold: FloatProperty(
        name="Unshot Light", description="Stop bouncing light when the light not yet "
        "distributed, counted where it will land, is below this fraction of the first "
        "bounce's (light that leaves into the sky does not count)", default=0.01,
        **bounds("indirect_threshold"), soft_min=1e-4, precision=4, subtype='FACTOR')
    indirect_bounces: IntProperty(
        name="Max Bounces", description="Indirect bounces at most (as Cycles' Diffuse "
        "bounces); the bake usually stops earlier, on Unshot Light", default=64,
        **bounds("indirect_bounces"))
    form_factors: EnumProperty(
        name="Form Factors", description="How bounced light finds the surfaces it reaches",
        items=(('AUTO', "Automatic", "Analytic factors for scenes of few patches, the "
                "hemicube for scenes of many (its cost does not grow with the number of "
                "patches); the default"),
               ('ANALYTIC', "Analytic", "Exact point-to-patch factors with shadow rays "
                "(Jacob's EQ.7)"),
               ('HEMICUBE', "Hemicube", "Cohen and Greenberg's hemicube at every element, "
                "cast by rays: one pass for all patches; aliases small or distant patches "
                "(texels between elements are refined with analytic factors either way)")),
        default='AUTO')
    hemicube_resolution: IntProperty(
        name="Hemicube Resolution", description="Cells across the hemicube's top face "
        "(3 res² rays per receiver)", default=32, **bounds("hemicube_resolution"), step=2, subtype='PIXEL')
    indirect_ambient: BoolProperty(
        name="Ambient Term", description="Spread the light the inter-reflection has not "
        "shot yet evenly over the scene, as much of it as the shots so far saw land and "
        "reflect (so the stop at Unshot Light, or Esc, does not leave the bake darker); "
        "off: only the light shot", default=True)
    cancel_keeps: BoolProperty(
        name="Keep Partial Bake", description="Esc during the indirect pass keeps the maps "
        "as far as they got (direct light and the bounces so far); off restores the scene "
        "as it was before the bake", default=True)
    last_bake_seconds: FloatProperty(name="Last Bake Time", default=0.0, min=0.0,
                                     subtype='TIME_ABSOLUTE', unit='TIME_ABSOLUTE')
    last_bake_map_mode: StringProperty(
        name="Last Bake Maps", description="What the last bake's maps hold: 'RADIANCE' "
        "or 'LIGHTING' (Automatic resolved)", default="")
    last_bake_texels: IntProperty(name="Last Bake Texels", default=0, min=0)
    last_bake_group_seconds: FloatProperty(
        name="Light Groups Time", description="Seconds of the last bake spent on its light "
        "groups' bakes (part of Last Bake Time)", default=0.0, min=0.0,
        subtype='TIME_ABSOLUTE', unit='TIME_ABSOLUTE')
    last_bake_ledger: FloatVectorProperty(
        name="Energy Ledger", size=4, default=(0.0, 0.0, 0.0, 0.0),
        description="Where the last bake's bounced light went, shares of the power shot: "
        "received by surfaces, left into the world, met surfaces that were not baked, lost")
    last_bake_world_share: FloatProperty(name="World Share", description="Fraction of "
                                         "the last bake's direct light that came from "
                                         "the world", default=0.0, min=0.0, max=1.0,
                                         subtype='FACTOR')
    settings_version: IntProperty(
        name="Settings Version", description="How the settings are stored (1: angles in "
        "radians; addon/versioning.py)", default=0, min=0)
    bake_light_groups: BoolProperty(
        name="Light Groups", description="Bake one map set per light group (the Light "
        "Group of lights, emissive objects and the world, as Cycles uses them) beside the "
        "full bake: the display sums them with a colour and intensity per group. Costs "
        "one more bake per group", default=True)
    light_groups: CollectionProperty(type=ShadowMapsLightGroup, name="Light Groups")
    objects: EnumProperty(
        name="Objects", description="Which mesh objects the operators work on",
        items=(('SELECTED', "Selected", "Selected mesh objects"),
               ('ALL', "All", "All visible mesh objects of the scene")),
        default='SELECTED')


class ShadowMapsObjectSettings(bpy.types.PropertyGroup):
    """Per-object overrides."""

    texel_size: FloatProperty(
        name="Texel Size Override", description="Texel size of this object's maps in metres; "
        "0 uses the scene's", default=NO_OVERRIDE, min=NO_OVERRIDE, soft_max=1.0, precision=4,
        subtype='DISTANCE', unit='LENGTH')


class ShadowMapsProgress(bpy.types.PropertyGroup):
    """State of a running bake (window manager: never saved in the .blend)."""

    running: BoolProperty(default=False)
    done: IntProperty(default=0)
    total: IntProperty(default=0)
    eta: FloatProperty(default=-1.0)
    phase: StringProperty(default="")
    unshot: FloatProperty(default=1.0)
    #: set by the command line's SIGINT / SIGTERM handler (addon/cli_guard.py)
    cancel: BoolProperty(default=False)


classes = (ShadowMapsLightGroup, ShadowMapsSceneSettings, ShadowMapsObjectSettings, ShadowMapsProgress)
pointers = ((bpy.types.Scene, "shadow_maps", ShadowMapsSceneSettings),
            (bpy.types.Object, "shadow_maps", ShadowMapsObjectSettings),
            (bpy.types.WindowManager, "shadow_maps_progress", ShadowMapsProgress))
