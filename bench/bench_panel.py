"""How long the Shadow Maps panel takes to draw, and to refresh its figures.

    .venv/bin/python bench/bench_panel.py [--quads 224] [--repeat 50]

A plane of ``quads``² quads (224: 100,352 triangles) as the only object. Printed:
the refresh (``addon/panel_state.refresh``: the estimate, the out-of-date check,
the Automatic maps decision; run after updates, in a timer), the exact count laid
out object by object (``count_one``, the timer's next ticks), and the draw of the
main panel and its six sub-panels with the figures cached (median of ``repeat``).
The bpy module has no window: the draw runs against a layout that records the
calls (as tests/blender/test_panel.py); Blender's own layout work is not in it.
In a real window ``scripts/ui_window.py`` shows the panel drawn.
"""
import argparse
import statistics
import time

import _path  # noqa: F401  (the checkout as package shadow_maps)


class _Layout:
    """Accepts every layout call; each returns a sub-layout."""

    def __getattr__(self, name):
        return lambda *args, **kwargs: _Layout()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quads", type=int, default=224)
    parser.add_argument("--repeat", type=int, default=50)
    args = parser.parse_args(argv)
    import bpy
    import shadow_maps
    from shadow_maps.addon import panel_state, panels
    shadow_maps.register()
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=args.quads, y_subdivisions=args.quads,
                                    size=10.0)
    triangles = 2 * len(bpy.context.object.data.polygons)
    bpy.context.scene.shadow_maps.objects = 'ALL'
    bpy.context.view_layer.update()
    t0 = time.perf_counter()
    st = panel_state.refresh(bpy.context)
    refresh = time.perf_counter() - t0
    t0 = time.perf_counter()
    while panel_state.count_one(bpy.context, limit=False):
        pass
    counted = time.perf_counter() - t0
    st = panel_state.refresh(bpy.context)
    fake = type("Panel", (), {})()
    times = []
    for _ in range(args.repeat):
        fake.layout = _Layout()
        t0 = time.perf_counter()
        for cls in panels.classes:
            cls.draw(fake, bpy.context)
        times.append(time.perf_counter() - t0)
    print(f"bench_panel: {triangles:,} triangles: refresh {1000 * refresh:.1f} ms, exact "
          f"count {1000 * counted:.0f} ms ({st.text}), draw of the 7 panels "
          f"{1000 * statistics.median(times):.3f} ms (median of {args.repeat})")


if __name__ == "__main__":
    main()
