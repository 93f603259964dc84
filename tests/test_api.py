"""The top-level namespace: everything in ``__all__`` imports, and lazily."""

import subprocess
import sys

import pinavoid


def test_everything_in_all_imports():
    for name in pinavoid.__all__:
        assert getattr(pinavoid, name) is not None, name


def test_lazy_names_are_the_submodules_objects():
    from pinavoid.simulate import simulate
    from pinavoid.solver import AvoidanceSolver

    assert pinavoid.AvoidanceSolver is AvoidanceSolver
    assert pinavoid.simulate is simulate


def test_unknown_attribute_is_an_attribute_error():
    try:
        pinavoid.no_such_name  # noqa: B018
    except AttributeError as exc:
        assert "no_such_name" in str(exc)
    else:  # pragma: no cover
        raise AssertionError("expected AttributeError")


def test_import_and_help_do_not_load_pinocchio_or_coal():
    code = (
        "import sys, contextlib, io\n"
        "import pinavoid, pinavoid.cli\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try:\n"
        "        pinavoid.cli.main(['--help'])\n"
        "    except SystemExit:\n"
        "        pass\n"
        "print(sorted(m for m in ('pinocchio', 'coal', 'numpy') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = out.stdout.strip()
    assert "pinocchio" not in loaded and "coal" not in loaded, loaded
