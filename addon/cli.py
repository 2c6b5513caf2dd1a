"""Command line: ``blender -b -c shadow_maps <command> ...``.

The same commands run from a plain Python with the bpy wheel through
``scripts/shadow_maps_cli.py``. Every command returns exit code 0 on success
and 1 with a one-line reason on failure (``shadow_maps: error: ...`` naming the
file, object or option, never a traceback): options are checked where they are
parsed (finite, in range), and one guard in :func:`main` turns whatever else goes
wrong into that line. Files are written only where the command line asks.
"""

import argparse
import math
import os
import sys

import bpy

from .cli_bake import cmd_bake
from .cli_common import (BLEND_EXTENSIONS, HTF_EXTENSIONS, CommandError, check_target,
                         extension_of, first_line, limit, number, open_input, require,
                         run_operator, save_blend, setting, write_output)

CLI_ID = "shadow_maps"


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line (``shadow_maps: error: ...``), not usage + exit."""

    def error(self, message):
        raise CommandError(f"{message} (see {self.prog} --help)")


def cmd_convert(args):
    """HTF/HPF <-> .blend (and .blend -> .blend, .htf -> .hpf)."""
    open_input(args.input)
    write_output(args.output)
    print(f"shadow_maps: wrote {args.output}")


def _load_htf(path):
    from ..core import htf   # lazy: what this command needs
    try:
        return htf.load(path)
    except htf.HTFError as error:
        raise CommandError(str(error)) from None


def _all_meshes_operator(op, **kwargs):
    """Run a Shadow Maps operator on every mesh object of the open .blend."""
    bpy.context.scene.shadow_maps.objects = 'ALL'
    run_operator(op, **kwargs)


def cmd_cluster(args):
    """htfclust: give adjacent polygons within -w degrees one face index."""
    require(args.input, HTF_EXTENSIONS + BLEND_EXTENSIONS)
    output = args.output or args.input
    check_target("cluster: the output", output)
    if extension_of(args.input) in HTF_EXTENSIONS:
        from ..core import cluster, htf   # lazy: what this command needs
        soup = _load_htf(args.input)
        result = cluster.cluster_polygons(
            soup.points, soup.poly_offsets, soup.poly_indices, args.angle, args.epsilon,
            materials=soup.face_material[soup.poly_face], keep_materials=args.keep_materials)
        out = htf.PolygonSoup.grouped(soup.points, soup.poly_offsets, soup.poly_indices,
                                      result.face, soup.face_material[soup.poly_face],
                                      radiosity=soup.radiosity)
        htf.dump(out, output)
        print(f"shadow_maps: {result.n_faces} faces "
              f"({len(result.degenerate)} degenerate polygons) -> {output}")
        return
    open_input(args.input)
    settings = bpy.context.scene.shadow_maps
    settings.cluster_angle = math.radians(args.angle)       # degrees on the command line
    settings.cluster_epsilon = args.epsilon
    settings.keep_materials = args.keep_materials
    _all_meshes_operator(bpy.ops.shadow_maps.cluster)
    save_blend(output)
    print(f"shadow_maps: clustered -> {output}")


def cmd_views(args):
    """htffac: one view per face, written as <input>.fac (HTF) or into the .blend."""
    require(args.input, HTF_EXTENSIONS + BLEND_EXTENSIONS)
    if extension_of(args.input) in HTF_EXTENSIONS:
        from ..core import fac, views   # lazy: what this command needs
        output = args.output or os.path.splitext(args.input)[0] + ".fac"
        check_target("views: the output", output)     # a planted link, before the work
        soup = _load_htf(args.input)
        # The report's files: Y up, winding detected from the solid's signed volume.
        result = views.compute_views(soup.points, soup.poly_offsets, soup.poly_indices,
                                     soup.poly_face, args.epsilon,
                                     max_resolution=args.max_resolution, up=(0.0, 1.0, 0.0),
                                     winding="auto", n_faces=soup.n_faces)
        fac.write(output, result)
        print(f"shadow_maps: {result.n_faces} views -> {output}")
        return
    if args.epsilon < limit("texel_size").low:
        raise CommandError(f"argument -e: a .blend's texel size must be at least "
                           f"{limit('texel_size').low:g}, "
                           f"got {args.epsilon!r}")
    open_input(args.input)
    settings = bpy.context.scene.shadow_maps
    settings.texel_size, settings.max_resolution = args.epsilon, args.max_resolution
    _all_meshes_operator(bpy.ops.shadow_maps.views)
    output = args.output or args.input
    save_blend(output)
    print(f"shadow_maps: views and ShadowMap UVs -> {output}")


def cmd_export_gltf(args):
    """A baked .blend as glTF 2.0 with its maps (``addon/gltf_export.py``)."""
    require(args.input, BLEND_EXTENSIONS)
    if extension_of(args.output) not in (".glb", ".gltf"):
        raise CommandError(f"{args.output}: expected a .glb or .gltf output")
    folder = os.path.dirname(os.path.abspath(args.output))
    if not os.path.isdir(folder):
        raise CommandError(f"{args.output}: the folder {folder} does not exist")
    open_input(args.input)
    from . import gltf_export   # lazy: what this command needs
    try:
        report = gltf_export.export_gltf(bpy.context, args.output, form=args.form.upper(),
                                         exposure=args.exposure, hdr=args.hdr)
    except gltf_export.ExportError as error:
        raise CommandError(f"{args.input}: {error}") from None
    for line in report["warnings"]:
        print(f"shadow_maps: warning: {line}", flush=True)
    for name, fraction in report["clipped"].items():
        if fraction > 0.01:
            print(f"shadow_maps: warning: '{name}': {100 * fraction:.1f} % of the texels "
                  f"clip at exposure {args.exposure:g}", flush=True)
    print(f"shadow_maps: {report['objects']} baked object(s), {report['images']} map "
          f"image(s), form {args.form} -> {args.output}")
    for path in report["hdr"]:
        print(f"shadow_maps: HDR map -> {path}")


def build_parser():
    parser = _Parser(
        prog="blender -b -c shadow_maps",
        description="Shadow Maps: bake diffuse radiosity into textures (Jacob 1993).")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("convert", help="convert between .blend and HTF/HPF")
    p.add_argument("input", help=".blend, .htf or .hpf")
    p.add_argument("output", help=".blend, .htf (triangulated) or .hpf")
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("cluster", help="htfclust: group polygons into faces")
    p.add_argument("input", help=".htf/.hpf (rewritten with the faces) or .blend")
    p.add_argument("output", nargs="?", help="default: overwrite the input")
    p.add_argument("-w", dest="angle", type=setting("cluster_angle"), default=1.0,
                   help="largest normal difference inside a face, degrees (default 1)")
    p.add_argument("-e", dest="epsilon", type=setting("cluster_epsilon"), default=1e-5,
                   help="weld distance for shared vertices (default 1e-5)")
    p.add_argument("--keep-materials", action="store_true",
                   help="never put polygons of different materials in one face")
    p.set_defaults(func=cmd_cluster)

    p = sub.add_parser("views", help="htffac: one projection view per face")
    p.add_argument("input", help=".htf/.hpf (writes <input>.fac) or .blend (ShadowMap UVs)")
    p.add_argument("output", nargs="?", help=".fac path (HTF input) or .blend path")
    p.add_argument("-e", dest="epsilon", type=number(float, 0.0, low_open=True),
                   default=0.05,
                   help="texel size: distance between map vertices (default 0.05)")
    p.add_argument("--max-resolution", type=setting("max_resolution"), default=2048,
                   help="largest map side in texels (default 2048)")
    p.set_defaults(func=cmd_views)

    p = sub.add_parser("bake", help="bake direct light into shadow maps")
    p.add_argument("input", help=".blend file")
    p.add_argument("--texel-size", type=setting("texel_size"),
                   help=f"metres between map vertices (at least {limit('texel_size').low:g})")
    p.add_argument("--quality", type=setting("shadow_quality"),
                   help=f"shadow quality, {limit('shadow_quality').low:g} to "
                   f"{limit('shadow_quality').high:g} (default: the scene's)")
    p.add_argument("--direct-only", action="store_true",
                   help="no inter-reflection (default: the scene's Indirect Light setting)")
    p.add_argument("--no-world", action="store_true",
                   help="leave out the world's light (background, HDRI, sky)")
    p.add_argument("--bounces", type=setting("indirect_bounces", low=0),
                   help=f"indirect bounces at most, 0 to {limit('indirect_bounces').high:g} "
                   "(0 = direct only)")
    p.add_argument("--unshot", type=setting("indirect_threshold"), help="stop bouncing "
                   "when the light not yet distributed that will land on a surface is below "
                   f"this fraction of the first bounce's, {limit('indirect_threshold').low:g}"
                   f" to {limit('indirect_threshold').high:g} (default 0.01)")
    p.add_argument("--form-factors", choices=("auto", "analytic", "hemicube"),
                   help="how bounced light finds its receivers (default: the scene's)")
    p.add_argument("--maps", choices=("auto", "radiance", "lighting"),
                   help="what the maps store: radiance (the light leaving the surfaces, "
                   "shown as it is), lighting (the light arriving, multiplied with the "
                   "materials' own colours at display time) or auto (lighting where a "
                   "material's colour is textured, else radiance); default: the scene's")
    p.add_argument("--live-specular", action="store_true",
                   help="lighting maps: keep the materials' specular lobes live in Eevee")
    p.add_argument("--directional", action="store_true",
                   help="lighting maps: also bake the direct light's direction, so that "
                   "normal maps and bump respond to it")
    p.add_argument("--out", metavar="FOLDER",
                   help="write the maps as OpenEXR files into this folder (created when "
                   "missing; files it holds that Shadow Maps did not write are never "
                   "replaced)")
    p.add_argument("--save", action="store_true",
                   help="save the .blend, maps as //shadow_maps/<scene>/*.exr beside it; "
                   "without --save nothing is written beside the input")
    p.add_argument("--preview", help="render the scene camera with Eevee to this PNG")
    p.add_argument("--yes", action="store_true",
                   help="bake even when the estimate says it takes over an hour")
    p.add_argument("--memory-limit", type=number(float, 0.0, low_open=True),
                   help="GiB the bake may use (default 80%% "
                   "of this machine's memory)")
    p.add_argument("--scheduler", metavar="tcp://host:port",
                   help="bake on this Dask farm scheduler instead of locally (docs/farm.md)")
    p.add_argument("--online-mode", action="store_true",
                   help="allow network access for --scheduler (Blender's online access)")
    p.add_argument("--cache-dir", help="farm task cache folder (default: the user cache "
                   "folder, or $SHADOW_MAPS_CACHE)")
    p.add_argument("--atlas", choices=("object", "scene"),
                   help="one atlas per object, or the whole scene's maps in shared "
                   "atlas images (default: the scene's)")
    p.set_defaults(func=cmd_bake)

    p = sub.add_parser("export-gltf", help="a baked .blend as glTF 2.0 with its maps "
                       "(docs/gltf.md)")
    p.add_argument("input", help="baked .blend file")
    p.add_argument("output", help=".glb (binary) or .gltf (JSON, files beside it)")
    p.add_argument("--form", choices=("unlit", "lightmap"), default="unlit",
                   help="unlit: the maps as base colour of KHR_materials_unlit materials "
                   "(any viewer); lightmap: the materials kept, the maps as MOZ_lightmap "
                   "(needs lighting maps); default unlit")
    p.add_argument("--exposure", type=number(float, -16.0, 16.0), default=0.0,
                   help="stops the maps are scaled by before the 8-bit sRGB encoding "
                   "(default 0)")
    p.add_argument("--hdr", action="store_true",
                   help="also write the float maps as OpenEXR files beside the output")
    p.set_defaults(func=cmd_export_gltf)
    return parser


def main(argv):
    """Run one command. Returns the process exit code."""
    from .cli_guard import Cancelled, Signals   # lazy: what this command needs
    parser = build_parser()
    args = None
    signals = Signals()
    try:
        signals.install()
        args = parser.parse_args(argv)
        args.signals = signals
        args.func(args)
        signals.check()
    except SystemExit as exit_:        # --help
        return int(exit_.code or 0) and 1
    except CommandError as error:
        if signals.received is not None:
            return _cancelled(signals.received)
        return _error(str(error))
    except Cancelled as cancel:
        return _cancelled(cancel.signum)
    except KeyboardInterrupt:
        return _cancelled(signals.received or 2)
    except Exception as error:         # anything else: one line, never a traceback
        if signals.received is not None:
            return _cancelled(signals.received)
        where = getattr(args, "input", None)
        text = f"{type(error).__name__}: {first_line(error)}"
        return _error(f"{where}: {text}" if where else text)
    finally:
        signals.restore()
    return 0


def _cancelled(signum):
    """Print "cancelled"; returns 128 + the signal's number (130 SIGINT, 143 SIGTERM)."""
    print("shadow_maps: cancelled", file=sys.stderr, flush=True)
    return 128 + int(signum)


def _error(message):
    """Print the one-line reason; returns exit code 1."""
    line = " ".join(str(message).split()) or "failed"
    print(f"shadow_maps: error: {line}", file=sys.stderr, flush=True)
    return 1


# The registration handle Blender gives back (needed to unregister): registration
# bookkeeping like bpy's own handler lists, not data; a Python object, it cannot
# live in a Blender property.
_handle = []


def register():
    if hasattr(bpy.utils, "register_cli_command"):
        _handle.append(bpy.utils.register_cli_command(CLI_ID, main))


def unregister():
    while _handle:
        bpy.utils.unregister_cli_command(_handle.pop())
