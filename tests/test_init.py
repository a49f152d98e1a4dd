"""The package face: curated exports that load lazily."""


def test_package_exports_load_lazily():
    import subprocess
    import sys

    code = ("import sys, drumctl; assert 'numba' not in sys.modules; "
            "drumctl.TransitionModel; drumctl.SpeedScheduledModel; drumctl.CellGrid")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_no_export_takes_the_name_of_a_module():
    # an export named like a submodule would replace the module on the package once used
    # (``from drumctl import quickstart`` gave the function, not the module)
    import pkgutil

    import drumctl

    modules = {m.name for m in pkgutil.iter_modules(drumctl.__path__)}
    assert not modules & set(drumctl.__all__)
