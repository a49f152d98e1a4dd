"""Line coverage of the core modules by the default test suite, numba kernels included.

Coverage cannot see inside compiled numba functions, so the study runs twice and adds the two:

1. the default suite (the README's test command, ``-m 'not slow'``) as it runs in CI, with the
   kernels compiled;
2. the tests whose scenes are small enough to run the kernels as Python
   (``NUMBA_DISABLE_JIT=1``, :data:`KERNEL_TESTS`): the contact law, the stepper, the cell
   assignment, the Markov counting and the spectral kernels.

It prints, per core module (a package counts as one), the statements, those run, the share and
the lines no test runs, and writes the same as JSON with ``--json``. It is a study, not part of
CI: the suite under coverage takes about twice its usual time.

Examples::

    python studies/line_coverage.py --json docs/quality/coverage.json
    python studies/line_coverage.py --kernels-only        # only the second run (a minute)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CORE_MODULES = ("drumctl/dem/contact.py", "drumctl/dem/integrate.py", "drumctl/markov",
                "drumctl/analysis.py", "drumctl/surrogate.py", "drumctl/schedule",
                "drumctl/cells.py", "drumctl/stochastic.py")

_IMPACT = "tests/dem/test_impact.py::"
KERNEL_TESTS = (
    "tests/dem/test_contact.py", "tests/dem/test_integrate.py",
    _IMPACT + "test_1_elastic_normal_impact_of_two_spheres",
    _IMPACT + "test_2_elastic_sphere_wall_impact",
    _IMPACT + "test_4_oblique_impact_gross_sliding",
    "tests/test_cells.py", "tests/test_analysis.py", "tests/markov",
)


def _run(data_file: Path, tests, *, nojit: bool) -> int:
    env = dict(os.environ, COVERAGE_FILE=str(data_file), MPLBACKEND="Agg")
    if nojit:
        env["NUMBA_DISABLE_JIT"] = "1"
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--cov=drumctl",
           "--cov-branch", "--cov-report=", *tests]
    print("+", "NUMBA_DISABLE_JIT=1" if nojit else "", " ".join(cmd[1:]), flush=True)
    return subprocess.run(cmd, cwd=ROOT, env=env).returncode


def _files(module: str) -> list[Path]:
    path = ROOT / module
    return sorted(path.rglob("*.py")) if path.is_dir() else [path]


def report(data_file: Path) -> list[dict]:
    """Per core module: statements, statements run, share, and the lines not run."""
    import coverage

    cov = coverage.Coverage(data_file=str(data_file))
    cov.load()
    rows = []
    for module in CORE_MODULES:
        statements = missing = 0
        lines = {}
        for path in _files(module):
            _, stmts, _, miss, text = cov.analysis2(str(path))
            statements += len(stmts)
            missing += len(miss)
            if text:
                lines[path.relative_to(ROOT).as_posix()] = text
        rows.append({"module": module, "statements": statements, "run": statements - missing,
                     "percent": 100.0 * (statements - missing) / max(statements, 1),
                     "missing": lines})
    return rows


def table(rows) -> str:
    out = [f"{'module':<26} {'lines':>6} {'run':>6} {'share':>7}"]
    for r in rows:
        out.append(f"{r['module']:<26} {r['statements']:>6} {r['run']:>6} "
                   f"{r['percent']:>6.1f}%")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the table and the lines not run here")
    ap.add_argument("--kernels-only", action="store_true",
                    help="only the run of the kernel tests without JIT")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        parts = []
        if not args.kernels_only:
            parts.append(Path(tmp) / ".coverage.suite")
            if _run(parts[-1], [], nojit=False):
                print("the default suite failed: coverage of a failing suite is not reported")
                return 1
        parts.append(Path(tmp) / ".coverage.kernels")
        if _run(parts[-1], KERNEL_TESTS, nojit=True):
            print("the kernel tests failed without JIT")
            return 1
        import coverage

        combined = Path(tmp) / ".coverage"
        cov = coverage.Coverage(data_file=str(combined))
        cov.combine([str(p) for p in parts])
        cov.save()
        rows = report(combined)
    print(table(rows))
    for r in rows:
        for path, text in r["missing"].items():
            print(f"  {path}: {text}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.json.with_name(args.json.name + ".tmp")
        tmp.write_text(json.dumps({"kernels_only": args.kernels_only, "modules": rows},
                                  indent=1))
        tmp.replace(args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
