"""Run the ``shadow_maps`` command line from a plain Python with the bpy wheel.

    python scripts/shadow_maps_cli.py <command> [args...]

is the same as ``blender -b -c shadow_maps <command> [args...]`` for users
without a Blender binary. The checkout is loaded as the package
``shadow_maps`` whatever its folder is called.
"""
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from checkout import alias_checkout  # noqa: E402


def load_extension(name="shadow_maps"):
    """Import the checkout as package ``name`` and register it with Blender."""
    module = alias_checkout(name)
    module.register()
    return module


def main(argv=None):
    import signal
    if hasattr(signal, "pthread_sigmask"):
        # SIGINT / SIGTERM wait until the command's handlers are in (addon/cli_guard.py):
        # a signal during the imports cut them in half (segfaults, half-made modules)
        signal.pthread_sigmask(signal.SIG_BLOCK, (signal.SIGINT, signal.SIGTERM))
    try:
        import bpy  # noqa: F401  (Blender as a Python module)
    except ImportError:
        print("shadow_maps: error: the bpy module is not installed "
              "(pip install 'bpy==4.5.*' with Python 3.11)", file=sys.stderr)
        return 1
    extension = load_extension()
    from shadow_maps.addon import cli
    try:
        return cli.main(sys.argv[1:] if argv is None else argv)
    finally:
        # the exit code is chosen: a signal now would end the process mid-unregister
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        # Blender as a module crashes at interpreter exit while add-on classes
        # are still registered: unregister first.
        extension.unregister()


if __name__ == "__main__":
    sys.exit(main())
