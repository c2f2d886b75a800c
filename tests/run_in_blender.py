"""Run the test suite with a real Blender's own Python (not the ``bpy`` module of the venvs).

    blender --background --factory-startup --python tests/run_in_blender.py [-- PYTEST ARGS]

Blender's Python has no pytest. This script finds one, in this order, and appends it to
``sys.path`` (appended, so that Blender's own ``bpy`` and numpy keep priority):

1. ``$CAUSTIC_PYTEST_PATH`` (a folder, or several separated by ``os.pathsep``);
2. ``build/blender-site``, made once with Blender's Python and pip:
   ``blender --background --factory-startup --python-expr "import subprocess, sys;
   subprocess.check_call([sys.executable, '-m', 'pip', 'install', '--target', 'build/blender-site',
   'pytest', 'OpenEXR==3.5.3', 'moderngl==5.13.0', 'glcontext==3.1.0'])"``;
3. the repository's ``.venv`` site-packages (CPython 3.11 like Blender 4.2-5.0's, so its pure-Python
   pytest and its compiled OpenEXR/moderngl wheels load).

The default arguments are ``-q tests``; anything after ``--`` replaces them. Tests that start a
subprocess with ``sys.executable`` and ``import bpy`` (the command line, the extension install)
need a Python with the bpy module; under Blender ``sys.executable`` is Blender's bundled Python,
so pass ``-k "not cli and not extension"`` to leave them out. Blender exits with pytest's code.
"""

import glob
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _candidates():
    env = os.environ.get("CAUSTIC_PYTEST_PATH")
    if env:
        yield from env.split(os.pathsep)
    yield os.path.join(ROOT, "build", "blender-site")
    yield from sorted(glob.glob(os.path.join(ROOT, ".venv", "lib", "python3*", "site-packages")))


def find_pytest():
    """Import pytest, adding the first folder that has it to the end of sys.path."""
    try:
        import pytest

        return pytest
    except ImportError:
        pass
    for folder in _candidates():
        if os.path.isdir(os.path.join(folder, "pytest")) or os.path.isdir(os.path.join(folder, "_pytest")):
            sys.path.append(folder)
            import pytest

            return pytest
    raise SystemExit(
        "run_in_blender: no pytest for Blender's Python; set CAUSTIC_PYTEST_PATH or install one with "
        "pip --target build/blender-site (see this file's docstring)"
    )


def pytest_args(argv):
    args = argv[argv.index("--") + 1 :] if "--" in argv else []
    return args or ["-q", os.path.join(ROOT, "tests")]


def main():
    if ROOT not in sys.path:
        sys.path.insert(0, ROOT)
    os.chdir(ROOT)
    pytest = find_pytest()
    import bpy

    python = sys.version.split()[0]
    print(f"run_in_blender: Blender {bpy.app.version_string}, Python {python}, pytest {pytest.__version__}")
    code = pytest.main(["-p", "no:cacheprovider", *pytest_args(sys.argv)])
    sys.stdout.flush()
    sys.exit(int(code))


if __name__ == "__main__":
    main()
