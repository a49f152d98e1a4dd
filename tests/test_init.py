"""The package face: curated exports that load lazily."""


def test_package_exports_load_lazily():
    import subprocess
    import sys

    code = ("import sys, drumctl; assert 'numba' not in sys.modules; "
            "drumctl.TransitionModel; drumctl.SpeedScheduledModel; drumctl.CellGrid")
    subprocess.run([sys.executable, "-c", code], check=True)
