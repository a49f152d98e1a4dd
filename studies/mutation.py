"""Mutation study: change one operator or constant of a core module, run its tests, count kills.

A mutant is the module with one small change (see :data:`OPERATORS`): an arithmetic operator
swapped, a comparison flipped at its boundary or negated, a number changed (``n -> n + 1``,
``x -> 2 x``, ``0.0 -> 1.0``), a condition or boolean negated, one term of a sum dropped, a
returned value replaced by 0. A mutant that the tests let pass (it *survives*) marks a change of
behaviour nothing checks, or an equivalent mutant (no behaviour changed); the survivors are
listed with ``file:line original -> mutated`` so that a person can tell which.

Nothing in the working tree is touched: each worker copies ``drumctl/``, ``tests/`` and
``pyproject.toml`` to a temporary folder, writes the mutant there and runs pytest on it, with
the copy first on ``sys.path`` and numba's cache inside the copy. The test runs are forked from
the study process, which has imported numpy, scipy, numba, cvxpy, pytest and the rest once
(never drumctl): those imports cost more than most mutants' tests. Each mutant runs only the
tests that execute its lines, quickest first, stopping at the first failure: a baseline run
under coverage (``pytest-cov``, one context per test) maps every line of the module to the
tests that reach it; a mutant on a line no test reaches survives without a run
("uncovered"). Lines run at import time (module constants, defaults) select all mapped tests,
and so do lines inside compiled kernels, which coverage cannot see.

Numba: a mutant of a module under ``dem/`` would make every DEM kernel compile afresh (the
kernels' cache keys hash the DEM sources), so those modules run with ``NUMBA_DISABLE_JIT=1``
(``--numba auto``, the default), baseline included: the kernels run as Python, and only the DEM
tests short enough for that are mapped to them (:data:`EXTRA_TESTS`). Other modules' kernels
are small and compile per mutant. ``--numba jit`` / ``nojit`` force one or the other.

Outcomes: ``killed`` (a test failed), ``error`` (the mutant does not import or collect: killed
too), ``timeout`` (it ran past ``--timeout``: counted as killed, reported apart), ``survived``,
``uncovered`` (survived, no test reaches the line), ``equivalent`` (a survivor listed in
:data:`EQUIVALENT`, with the reason it changes nothing). Kill rate = (killed + error +
timeout) / (run - equivalent).

Examples::

    python studies/mutation.py --list                       # count the mutants per module
    python studies/mutation.py --sample 100 --seed 1 --workers 2 --json docs/quality/mutation.json
    python studies/mutation.py --report docs/quality/mutation.json   # the table again, no runs
    python studies/mutation.py --modules drumctl/analysis.py --tests drumctl/analysis.py=tests/
    python studies/mutation.py --modules drumctl/surrogate.py --functions _startup_revolution
    python studies/mutation.py --sample 100 --seed 20 --resume studies/out/mutation.json \
        --json studies/out/mutation.json                   # go on after a stop, or rerun the
                                                           # survivors after adding tests
"""

from __future__ import annotations

import argparse
import ast
import concurrent.futures
import functools
import json
import os
import random
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# The core modules; a path that has become a package (drumctl/markov.py -> drumctl/markov/) is
# followed to the folder, whose .py files are all mutated.
DEFAULT_MODULES = ("drumctl/dem/contact.py", "drumctl/dem/integrate.py", "drumctl/markov",
                   "drumctl/stochastic.py", "drumctl/analysis.py", "drumctl/surrogate.py",
                   "drumctl/schedule", "drumctl/cells.py")

# Tests beyond the mirrored test file (tests/<sub>/test_<name>.py). The DEM modules run their
# kernels as Python (NUMBA_DISABLE_JIT=1), where a drum run takes minutes: they get the
# impact tests that stay short that way (one impact each, about a second). Left out: the
# restitution sweep (20 impacts; the damping constant has its own test in test_contact) and
# the unequal spheres (2000 steps per contact; R* and m* per pair are checked in test_contact).
_IMPACT = "tests/dem/test_impact.py::"
_SHORT_IMPACTS = tuple(_IMPACT + name for name in (
    "test_1_elastic_normal_impact_of_two_spheres", "test_2_elastic_sphere_wall_impact",
    "test_3_restitution_does_not_depend_on_speed", "test_4_oblique_impact_gross_sliding",
    "test_sticking_impact_rolls_less_than_the_sliding_formula"))
EXTRA_TESTS = {
    "drumctl/dem/contact.py": _SHORT_IMPACTS + ("tests/dem/test_integrate.py",),
    "drumctl/dem/integrate.py": _SHORT_IMPACTS,
    # the step responses live in markov (counting) and surrogate (operators) and are tested
    # together in one file
    "drumctl/markov": ("tests/test_step_response.py",),
    "drumctl/surrogate.py": ("tests/test_step_response.py",),
    # schedule propagation, dead ends and the analysis along speed serve the surrogate
    "drumctl/analysis.py": ("tests/test_surrogate.py",),
}

# Surviving mutants that change no behaviour the code promises, each with the reason
# (studies/mutation_equivalent.json), keyed by file, source line, original and mutated text (a
# line number moves with every edit). Three kinds: no input tells the two apart; only the split
# of work changes (threads, a cheaper path); a comparison at a rounding tolerance, or the
# tolerance doubled, where only "within rounding" is promised. They are reported as
# "equivalent" and left out of the kill rate (the raw rate is printed beside it).
EQUIVALENT: dict[tuple[str, str, str, str], str] = {
    (e["path"], e["code"], e["original"], e["mutated"]): e["reason"]
    for e in json.loads((Path(__file__).with_name("mutation_equivalent.json")).read_text())}

OPERATORS = ("binop", "drop-term", "compare", "number", "bool", "negate-condition", "unary",
             "augassign", "return")

_BINOP_SWAP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult,
               ast.FloorDiv: ast.Div, ast.Mod: ast.Mult, ast.Pow: ast.Mult,
               ast.BitAnd: ast.BitOr, ast.BitOr: ast.BitAnd, ast.RShift: ast.LShift,
               ast.LShift: ast.RShift}
_CMP_SWAP = {ast.Lt: (ast.LtE, ast.Gt), ast.LtE: (ast.Lt, ast.GtE), ast.Gt: (ast.GtE, ast.Lt),
             ast.GtE: (ast.Gt, ast.LtE), ast.Eq: (ast.NotEq,), ast.NotEq: (ast.Eq,),
             ast.Is: (ast.IsNot,), ast.IsNot: (ast.Is,), ast.In: (ast.NotIn,),
             ast.NotIn: (ast.In,)}
_AUG_SWAP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult}
_FORK_LOCK = threading.Lock()
_JIT_NAMES = ("njit", "jit", "kernel", "factory_njit", "vectorize", "stencil")


# ---------------------------------------------------------------------- mutants
@dataclass(frozen=True)
class Mutant:
    """One change of one file: the text ``start:end`` (character offsets) becomes ``new``."""

    path: str          # relative to the repository root
    line: int
    end_line: int
    stmt_line: int     # first line of the statement holding it (coverage counts by those)
    col: int
    operator: str
    original: str
    mutated: str
    start: int
    end: int
    function: str
    jit: bool          # inside a numba kernel

    @property
    def ident(self) -> str:
        return f"{self.path}:{self.line}:{self.col}:{self.operator}:{self.mutated}"

    def apply(self, source: str) -> str:
        return source[:self.start] + self.mutated + source[self.end:]


def _offsets(source: str) -> list[int]:
    starts, pos = [0], 0
    for line in source.splitlines(keepends=True):
        pos += len(line)
        starts.append(pos)
    return starts


def _unparse(node) -> str:
    return ast.unparse(ast.fix_missing_locations(node))


def _is_docstring(node, parent) -> bool:
    return (isinstance(parent, ast.Expr) and isinstance(node, ast.Constant)
            and isinstance(node.value, str))


def _number_variants(value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return []
    if isinstance(value, int):
        return [repr(value + 1)]
    return ["1.0"] if value == 0.0 else [repr(2.0 * value)]


class _Collector(ast.NodeVisitor):
    """Walk a module and record the text replacements of every mutation site."""

    def __init__(self, source: str, path: str):
        self.source = source
        self.path = path
        self.lines = source.splitlines()
        self.line_start = _offsets(source)
        self.out: list[Mutant] = []
        self.stack: list[tuple[str, bool]] = []  # (function name, jit)
        self.stmts: list[int] = []  # first lines of the enclosing statements

    def visit(self, node):
        if isinstance(node, ast.stmt):
            self.stmts.append(node.lineno)
            try:
                return super().visit(node)
            finally:
                self.stmts.pop()
        return super().visit(node)

    # -- helpers
    def _span(self, node):
        a = self.line_start[node.lineno - 1] + _col(self.lines[node.lineno - 1], node.col_offset)
        b = self.line_start[node.end_lineno - 1] + _col(self.lines[node.end_lineno - 1],
                                                        node.end_col_offset)
        return a, b

    def _skip_line(self, node) -> bool:
        return "pragma: no mutate" in self.lines[node.lineno - 1]

    def _add(self, node, operator, new_text, span=None):
        if self._skip_line(node):
            return
        a, b = self._span(node) if span is None else span
        original = self.source[a:b]
        if new_text == original:
            return
        func, jit = self.stack[-1] if self.stack else ("<module>", False)
        self.out.append(Mutant(self.path, node.lineno, node.end_lineno,
                               self.stmts[-1] if self.stmts else node.lineno, node.col_offset,
                               operator, " ".join(original.split()), new_text, a, b, func,
                               jit))

    def _replace(self, node, operator, new_node, wrap=True):
        text = _unparse(new_node)
        self._add(node, operator, f"({text})" if wrap else text)

    # -- structure
    def visit_FunctionDef(self, node):
        # decorators and annotations are left alone; defaults are mutated
        jit = any(_decorator_name(d) in _JIT_NAMES for d in node.decorator_list) or (
            bool(self.stack) and self.stack[-1][1])
        for default in node.args.defaults + [d for d in node.args.kw_defaults if d]:
            self.visit(default)
        self.stack.append((node.name, jit))
        for stmt in node.body:
            self.visit(stmt)
        self.stack.pop()

    visit_AsyncFunctionDef = visit_FunctionDef

    def visit_ClassDef(self, node):
        for stmt in node.body:
            self.visit(stmt)

    def visit_JoinedStr(self, node):  # f-strings: message text, positions unreliable
        return

    def visit_Raise(self, node):  # error paths: the message is what they hold
        return

    def visit_Assert(self, node):
        return

    def visit_AnnAssign(self, node):
        if node.value is not None:
            self.visit(node.value)

    def visit_Expr(self, node):
        if isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            return  # docstring
        self.visit(node.value)

    def visit_Import(self, node):
        return

    visit_ImportFrom = visit_Import

    # -- mutation sites
    def visit_BinOp(self, node):
        swap = _BINOP_SWAP.get(type(node.op))
        if swap is not None and not _is_string_format(node):
            self._replace(node, "binop", ast.BinOp(node.left, swap(), node.right))
        if isinstance(node.op, (ast.Add, ast.Sub)) and not _is_string_format(node):
            self._replace(node, "drop-term", node.left)
            if isinstance(node.op, ast.Add):
                self._replace(node, "drop-term", node.right)
        self.generic_visit(node)

    def visit_Compare(self, node):
        for i, op in enumerate(node.ops):
            for new in _CMP_SWAP.get(type(op), ()):
                ops = list(node.ops)
                ops[i] = new()
                self._replace(node, "compare", ast.Compare(node.left, ops, node.comparators))
        self.generic_visit(node)

    def visit_Constant(self, node):
        if isinstance(node.value, bool):
            self._add(node, "bool", repr(not node.value))
            return
        for text in _number_variants(node.value):
            self._add(node, "number", text)

    def visit_UnaryOp(self, node):
        if isinstance(node.op, ast.Not):
            self._replace(node, "bool", node.operand)
        elif isinstance(node.op, ast.USub):
            if isinstance(node.operand, ast.Constant):
                self.visit(node.operand)
                return
            self._replace(node, "unary", node.operand)
        self.generic_visit(node)

    def visit_BoolOp(self, node):
        other = ast.Or() if isinstance(node.op, ast.And) else ast.And()
        self._replace(node, "bool", ast.BoolOp(other, node.values))
        self.generic_visit(node)

    def _negate(self, test):
        if isinstance(test, ast.UnaryOp) and isinstance(test.op, ast.Not):
            return  # "bool" drops the not already
        self._replace(test, "negate-condition", ast.UnaryOp(ast.Not(), test))

    def visit_If(self, node):
        self._negate(node.test)
        self.generic_visit(node)

    def visit_While(self, node):
        self._negate(node.test)
        self.generic_visit(node)

    def visit_IfExp(self, node):
        self._negate(node.test)
        self.generic_visit(node)

    def visit_AugAssign(self, node):
        swap = _AUG_SWAP.get(type(node.op))
        text_value = isinstance(node.value, ast.JoinedStr) or (
            isinstance(node.value, ast.Constant) and isinstance(node.value.value, str))
        if swap is not None and not text_value:
            a, t_end = self._span(node.target)
            v_start, b = self._span(node.value)
            text = (f"{self.source[a:t_end]} {_op_symbol(swap())}= "
                    f"{self.source[v_start:b]}")
            self._add(node, "augassign", text, span=(a, b))
        self.generic_visit(node)

    def visit_Return(self, node):
        v = node.value
        if v is not None and not (isinstance(v, ast.Constant) and v.value in (0, None)):
            a, b = self._span(v)
            self._add(v, "return", "0", span=(a, b))
        self.generic_visit(node)


def _col(line: str, byte_col: int) -> int:
    """ast column offsets count UTF-8 bytes; turn one into a character index."""
    return len(line.encode("utf-8")[:byte_col].decode("utf-8", errors="replace"))


def _decorator_name(d) -> str:
    while isinstance(d, ast.Call):
        d = d.func
    if isinstance(d, ast.Attribute):
        return d.attr
    return d.id if isinstance(d, ast.Name) else ""


def _is_string_format(node) -> bool:
    # "text" + x and "%s" % x build messages; leave them alone
    return any(isinstance(s, ast.JoinedStr) or (isinstance(s, ast.Constant)
                                                and isinstance(s.value, str))
               for s in (node.left, node.right))


def _op_symbol(op) -> str:
    return {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}[type(op)]


def mutants_of(path: Path, root: Path = ROOT) -> list[Mutant]:
    """Every mutation site of one file, in source order (see :func:`valid`)."""
    source = path.read_text()
    rel = path.resolve().relative_to(root).as_posix()
    c = _Collector(source, rel)
    c.visit(ast.parse(source))
    return sorted(c.out, key=lambda m: (m.start, m.operator, m.mutated))


def valid(m: Mutant, source: str) -> bool:
    """Whether the mutant is still Python (a text replacement can break the syntax)."""
    try:
        ast.parse(m.apply(source))
    except SyntaxError:
        return False
    return True


def module_files(spec: str, root: Path = ROOT) -> list[Path]:
    """Files of one module argument: a .py file, or every .py below a folder (a ``x.py`` that
    became the package ``x/`` is followed there)."""
    p = (root / spec).resolve()
    if not p.exists() and p.suffix == ".py" and p.with_suffix("").is_dir():
        p = p.with_suffix("")
    if p.is_dir():
        return sorted(q for q in p.rglob("*.py") if "__pycache__" not in q.parts)
    if p.is_file():
        return [p]
    raise SystemExit(f"--modules: {spec} is neither a .py file nor a folder under {root}")


def default_tests(spec: str, root: Path = ROOT) -> list[str]:
    """The tests mirroring a module: drumctl/a/b.py -> tests/a/test_b.py (and tests/a/b/ for a
    package), plus :data:`EXTRA_TESTS`; the whole default suite when none exists."""
    rel = Path(spec)
    parts = rel.with_suffix("").parts[1:]  # drop "drumctl"
    cands = [Path("tests", *parts[:-1], f"test_{parts[-1]}.py"), Path("tests", *parts)]
    found = [c.as_posix() for c in cands if (root / c).exists()]
    for extra in EXTRA_TESTS.get(rel.as_posix(), ()):
        if (root / extra.split("::")[0]).exists() and extra not in found:
            found.append(extra)
    return found or ["tests"]


# ---------------------------------------------------------------------- running
@dataclass
class Outcome:
    ident: str
    path: str
    line: int
    operator: str
    original: str
    mutated: str
    function: str
    status: str
    seconds: float
    n_tests: int
    detail: str = ""
    code: str = ""     # the mutated source line before the change, stripped


@dataclass
class ModuleReport:
    module: str
    files: list
    tests: list
    generated: int
    sampled: int
    baseline_seconds: float = 0.0
    outcomes: list = field(default_factory=list)

    def counts(self) -> dict:
        c = {k: 0 for k in ("killed", "error", "timeout", "survived", "uncovered",
                            "equivalent")}
        for o in self.outcomes:
            c[status_of(o)] += 1
        return c

    def kill_rate(self, raw: bool = False) -> float:
        """Killed share of the mutants run, the equivalent ones left out (``raw``: kept)."""
        c = self.counts()
        run = sum(c.values()) - (0 if raw else c["equivalent"])
        return (c["killed"] + c["error"] + c["timeout"]) / run if run else float("nan")


@functools.cache
def _source_lines(path: str) -> tuple[str, ...]:
    try:
        return tuple((ROOT / path).read_text().splitlines())
    except OSError:
        return ()


def _code(o) -> str:
    """The source line of an outcome, stripped (outputs without it: as the file holds it now)."""
    if o.code:
        return o.code
    lines = _source_lines(o.path)
    return lines[o.line - 1].strip() if 0 < o.line <= len(lines) else ""


def equivalence(o) -> str | None:
    """Why a surviving mutant changes no behaviour (:data:`EQUIVALENT`), or None."""
    if o.status not in ("survived", "uncovered"):
        return None
    return EQUIVALENT.get((o.path, _code(o), o.original, o.mutated))


def status_of(o) -> str:
    return "equivalent" if equivalence(o) else o.status


# Imported once by the study and inherited by every forked test run (the third-party imports
# take longer than most mutants' tests); drumctl itself is never imported here.
PRELOAD = ("numpy", "scipy.linalg", "scipy.sparse.csgraph", "scipy.special", "numba", "h5py",
           "matplotlib", "hypothesis", "pytest", "pytest_cov", "coverage", "cvxpy", "control",
           "tqdm")


def preload() -> None:
    import importlib

    # one thread per test run, and a backend that opens no window, before numpy and matplotlib
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    os.environ["MPLBACKEND"] = "Agg"
    for name in PRELOAD:
        try:
            importlib.import_module(name)
        except ImportError:
            pass
    assert not any(m == "drumctl" or m.startswith("drumctl.") for m in sys.modules)


def _forked_pytest(cwd: Path, args: list[str], nojit: bool, log: Path) -> int:
    """In the child: run pytest on the copy and return its exit code (never returns)."""
    code = 3
    try:
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        # fresh stream objects: a parent thread may have held the old ones' locks at the fork
        sys.stdout = open(1, "w", buffering=1, closefd=False)
        sys.stderr = open(2, "w", buffering=1, closefd=False)
        sys.dont_write_bytecode = True  # see Workspace.write
        os.chdir(cwd)
        sys.path.insert(0, str(cwd))
        os.environ["PYTHONPATH"] = str(cwd)
        import numba

        # read when a function is decorated, so setting it before drumctl is imported works
        numba.config.DISABLE_JIT = bool(nojit)
        numba.config.CACHE_DIR = str(cwd / ".numba_cache")
        import pytest

        code = int(pytest.main(args))
    except BaseException:  # noqa: BLE001 - anything the child raises ends it with an error code
        import traceback

        traceback.print_exc()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


class Workspace:
    """A private copy of the package and tests in which mutants are written and run."""

    def __init__(self, root: Path):
        self.dir = Path(tempfile.mkdtemp(prefix="drumctl-mutation-"))
        ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".hypothesis", "out")
        for name in ("drumctl", "tests"):
            shutil.copytree(root / name, self.dir / name, ignore=ignore)
        shutil.copy2(root / "pyproject.toml", self.dir / "pyproject.toml")

    def write(self, rel: str, text: str) -> None:
        """Write a file of the copy with a modification time never used before.

        Python's bytecode cache and numba's kernel cache tell a changed source by its size and
        modification time; a mutant of the same size written and undone within one clock tick
        would otherwise run stale code.
        """
        path = self.dir / rel
        path.write_text(text)
        self.stamp = max(getattr(self, "stamp", 0), time.time_ns()) + 1_000_000_000
        os.utime(path, ns=(self.stamp, self.stamp))

    def pytest(self, args, nojit: bool, timeout: float, full: bool = False):
        """Run pytest on the copy in a forked child; returns (exit code or None on timeout,
        seconds, output: all of it with ``full``, else its last line)."""
        args = ["-q", "-x", "-p", "no:cacheprovider", "--no-header", *args]
        log = self.dir / ".pytest.log"
        t0 = time.perf_counter()
        with _FORK_LOCK:  # fork from one thread at a time
            pid = os.fork()
        if pid == 0:
            _forked_pytest(self.dir, args, nojit, log)
        code = None
        while time.perf_counter() - t0 < timeout:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                code = os.waitstatus_to_exitcode(status)
                break
            time.sleep(0.05)
        else:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        secs = time.perf_counter() - t0
        shutil.rmtree(self.dir / ".hypothesis", ignore_errors=True)
        out = log.read_text(errors="replace") if log.exists() else ""
        if full:
            return code, secs, out
        lines = out.strip().splitlines()
        return code, secs, lines[-1] if lines else ""

    def close(self):
        shutil.rmtree(self.dir, ignore_errors=True)


def baseline(ws: Workspace, files: list[str], tests: list[str], nojit: bool, timeout: float):
    """One run of ``tests`` on the unchanged code, under coverage with a context per test.

    Returns ``(lines, durations, seconds)``: ``lines[file][line]`` is the set of test ids that
    run the line (``None`` for a line run at import time: every test), ``durations[test id]``
    the seconds the test took (its setup and teardown included).
    """
    args = [f"--cov={ws.dir / 'drumctl'}", "--cov-context=test", "--cov-report=",
            "--durations=0", "--durations-min=0", "-vv", *tests]
    code, secs, out = ws.pytest(args, nojit=nojit, timeout=timeout, full=True)
    cov_path = ws.dir / ".coverage"  # pytest-cov writes it in the run folder
    if code != 0:
        tail = out.strip().splitlines()[-1] if out and out.strip() else "timeout"
        raise SystemExit(f"baseline run of {tests} fails (exit {code}): {tail}")
    durations: dict[str, float] = {}
    for line in out.splitlines():
        m = re.match(r"^([0-9.]+)s (setup|call|teardown)\s+(\S.*)$", line)
        if m:
            durations[m.group(3)] = durations.get(m.group(3), 0.0) + float(m.group(1))
    import coverage

    data = coverage.CoverageData(basename=str(cov_path))
    data.read()
    out = {}
    for f in files:
        per_line = {}
        got = data.contexts_by_lineno(str(ws.dir / f))
        for line, contexts in got.items():
            ids = set()
            for ctx in contexts:
                if ctx == "":
                    ids = None
                    break
                ids.add(ctx.rsplit("|", 1)[0])
            per_line[line] = ids
        out[f] = per_line
    cov_path.unlink(missing_ok=True)
    return out, durations, secs


def select_tests(m: Mutant, lines: dict, tests: list[str], durations: dict, traced: bool):
    """Test ids reaching the mutant's lines, quickest first (with ``-x`` a mutant is then
    killed as early as it can be); ``tests`` when a line runs at import time or inside a
    compiled kernel (``traced=False``: coverage does not see it); [] if no test reaches it."""
    if m.jit and not traced:
        return list(tests)
    ids: set[str] = set()
    for line in range(min(m.stmt_line, m.line), m.end_line + 1):
        got = lines.get(line, set())
        if got is None:
            return list(tests)
        ids |= got
    return sorted(ids, key=lambda t: (durations.get(t, 0.0), t))


def run_mutant(ws: Workspace, m: Mutant, source: str, tests: list[str], nojit: bool,
               timeout: float) -> Outcome:
    base = dict(ident=m.ident, path=m.path, line=m.line, operator=m.operator,
                original=m.original, mutated=m.mutated, function=m.function,
                code=source.splitlines()[m.line - 1].strip())
    if not tests:
        return Outcome(**base, status="uncovered", seconds=0.0, n_tests=0)
    ws.write(m.path, m.apply(source))
    try:
        code, secs, tail = ws.pytest(tests, nojit=nojit, timeout=timeout)
    finally:
        ws.write(m.path, source)
    if code is None:
        status = "timeout"
    elif code == 0:
        status = "survived"
    elif code == 1:
        status = "killed"
    else:  # 2: interrupted / collection error, 3-5: internal, usage, no tests
        status = "error"
    return Outcome(**base, status=status, seconds=round(secs, 2), n_tests=len(tests),
                   detail=tail[-200:])


def write_json(path: Path, payload: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=1))
    os.replace(tmp, path)  # never a half-written file


def print_report(reports: list[ModuleReport], stream=sys.stdout) -> None:
    print(f"\n{'module':34} {'made':>5} {'run':>4} {'kill':>5} {'err':>4} {'t/o':>4} "
          f"{'surv':>5} {'uncov':>5} {'equiv':>5} {'rate':>7}", file=stream)
    for r in reports:
        c = r.counts()
        print(f"{r.module:34} {r.generated:5d} {len(r.outcomes):4d} {c['killed']:5d} "
              f"{c['error']:4d} {c['timeout']:4d} {c['survived']:5d} {c['uncovered']:5d} "
              f"{c['equivalent']:5d} {100 * r.kill_rate():6.1f}%", file=stream)
    print("rate: (killed + error + timeout) / (run - equivalent); raw, all run: " + ", ".join(
        f"{r.module} {100 * r.kill_rate(raw=True):.1f}%" for r in reports), file=stream)
    for r in reports:
        same = [o for o in r.outcomes if equivalence(o)]
        if same:
            print(f"\nequivalent in {r.module}:", file=stream)
            for o in sorted(same, key=lambda o: (o.path, o.line)):
                print(f"  {o.path}:{o.line} [{o.function}] {o.original!s} -> {o.mutated}: "
                      f"{equivalence(o)}", file=stream)
    for r in reports:
        alive = [o for o in r.outcomes if status_of(o) in ("survived", "uncovered")]
        if not alive:
            continue
        print(f"\nsurvivors in {r.module}:", file=stream)
        for o in sorted(alive, key=lambda o: (o.path, o.line)):
            tag = " (no test reaches it)" if o.status == "uncovered" else ""
            print(f"  {o.path}:{o.line} [{o.function}] {o.operator}: {o.original!s} -> "
                  f"{o.mutated}{tag}", file=stream)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--modules", nargs="+", default=list(DEFAULT_MODULES),
                    help="module files or package folders, relative to the repository "
                         "(default: the core modules)")
    ap.add_argument("--tests", action="append", default=[], metavar="MODULE=PATH[,PATH]",
                    help="test files or folders for one module (default: the mirrored test "
                         "file, see EXTRA_TESTS)")
    ap.add_argument("--suite", choices=("mirror", "default"), default="mirror",
                    help="'default': every module against the whole default suite (tests/)")
    ap.add_argument("--sample", type=int, default=None,
                    help="run a random sample of N mutants per module (default: all)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the sample")
    ap.add_argument("--operators", nargs="+", choices=OPERATORS, default=list(OPERATORS))
    ap.add_argument("--functions", nargs="+", default=None, metavar="NAME",
                    help="only the mutants inside these functions (the innermost one's name, "
                         "as --list shows it in brackets; default: all)")
    ap.add_argument("--workers", type=int, default=1, help="mutants run at once (default 1)")
    ap.add_argument("--timeout", type=float, default=None,
                    help="seconds per mutant (default: 3 x the baseline run + 30)")
    ap.add_argument("--numba", choices=("auto", "jit", "nojit"), default="auto",
                    help="auto: NUMBA_DISABLE_JIT=1 for modules under dem/, compiled elsewhere")
    ap.add_argument("--json", type=Path, default=None, help="write every outcome here")
    ap.add_argument("--list", action="store_true", help="only count and list the mutants")
    ap.add_argument("--report", type=Path, metavar="JSON",
                    help="only print the report of an earlier --json output (the equivalent "
                         "mutants as listed now)")
    ap.add_argument("--resume", type=Path, default=None, metavar="JSON",
                    help="take over the mutants killed in this earlier --json output and run "
                         "the others (survivors, timeouts, not yet run): to go on after a stop, "
                         "or to rerun the survivors after adding tests")
    args = ap.parse_args(argv)
    if args.sample is not None and args.sample < 1:
        ap.error(f"--sample {args.sample}: a positive number of mutants is required")
    if args.workers < 1:
        ap.error(f"--workers {args.workers}: at least 1 is required")
    if args.timeout is not None and not args.timeout > 0:
        ap.error(f"--timeout {args.timeout}: seconds > 0 are required")
    return args


def read_reports(path: Path) -> list[ModuleReport]:
    """The module reports of a --json output."""
    fields = set(ModuleReport.__dataclass_fields__) - {"outcomes"}
    reports = []
    for mod in json.loads(path.read_text())["modules"]:
        r = ModuleReport(**{k: v for k, v in mod.items() if k in fields})
        r.outcomes = [Outcome(**o) for o in mod["outcomes"]]
        reports.append(r)
    return reports


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.report is not None:
        print_report(read_reports(args.report))
        return 0
    overrides = {}
    for item in args.tests:
        mod, _, paths = item.partition("=")
        if not paths:
            raise SystemExit(f"--tests {item!r}: MODULE=PATH[,PATH] is required")
        overrides[mod] = paths.split(",")
    done = {}
    if args.resume is not None:
        earlier = json.loads(args.resume.read_text())
        done = {o["ident"]: Outcome(**o) for mod in earlier["modules"] for o in mod["outcomes"]
                if o["status"] in ("killed", "error")}
    plans = []
    for spec in args.modules:
        files = module_files(spec)
        rel_files = [f.relative_to(ROOT).as_posix() for f in files]
        tests = (["tests"] if args.suite == "default"
                 else overrides.get(spec) or default_tests(spec))
        muts = [m for f in files for m in mutants_of(f) if m.operator in args.operators
                and (args.functions is None or m.function in args.functions)]
        texts = {f.relative_to(ROOT).as_posix(): f.read_text() for f in files}
        # a shuffle cut at N: the sample of N is part of the sample of any larger N
        order = list(muts)
        if args.sample is not None:
            random.Random(f"{args.seed}:{spec}").shuffle(order)
        chosen = []
        for m in order:
            if args.sample is not None and len(chosen) == args.sample:
                break
            if valid(m, texts[m.path]):
                chosen.append(m)
        chosen.sort(key=lambda m: (m.path, m.start))

        plans.append((spec, rel_files, tests, muts, chosen))
    if args.list:
        for spec, _, tests, muts, chosen in plans:
            print(f"{spec}: {len(muts)} mutants ({len(chosen)} chosen) against {' '.join(tests)}")
            for m in chosen:
                print(f"  {m.path}:{m.line} [{m.function}] {m.operator}: {m.original} -> "
                      f"{m.mutated}")
        return 0

    try:
        import coverage  # noqa: F401
        import pytest_cov  # noqa: F401
    except ImportError as exc:
        raise SystemExit(f"the baseline run maps lines to tests under coverage, and {exc.name} "
                         "is not installed: pip install -e '.[dev]'") from None
    preload()
    spaces = [Workspace(ROOT) for _ in range(args.workers)]
    free = list(spaces)
    lock = threading.Lock()
    reports = []
    config = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    config["python"] = sys.version.split()[0]
    t_start = time.perf_counter()

    def dump():
        if args.json:
            write_json(args.json, {"config": config, "seconds": time.perf_counter() - t_start,
                                   "modules": [{**{k: v for k, v in asdict(r).items()
                                                   if k != "outcomes"},
                                                "counts": r.counts(),
                                                "kill_rate": r.kill_rate(),
                                                "raw_kill_rate": r.kill_rate(raw=True),
                                                "equivalent": {o.ident: equivalence(o)
                                                               for o in r.outcomes
                                                               if equivalence(o)},
                                                "outcomes": [asdict(o) for o in r.outcomes]}
                                               for r in reports]})

    try:
        for spec, rel_files, tests, muts, chosen in plans:
            report = ModuleReport(spec, rel_files, tests, len(muts), len(chosen))
            reports.append(report)
            nojit = args.numba == "nojit" or (args.numba == "auto" and "/dem/" in f"/{spec}")
            lines, durations, secs = baseline(spaces[0], rel_files, tests, nojit, timeout=3600)
            report.baseline_seconds = round(secs, 1)
            timeout = args.timeout or 5.0 * secs + 60.0
            sources = {f: (ROOT / f).read_text() for f in rel_files}
            print(f"{spec}: {len(chosen)} of {len(muts)} mutants, tests {' '.join(tests)}, "
                  f"baseline {secs:.0f} s, timeout {timeout:.0f} s", flush=True)

            def job(m, lines=lines, tests=tests, timeout=timeout, sources=sources,
                    durations=durations, nojit=nojit):
                with lock:
                    ws = free.pop()
                try:
                    sel = select_tests(m, lines.get(m.path, {}), tests, durations, nojit)
                    return run_mutant(ws, m, sources[m.path], sel, nojit, timeout)
                finally:
                    with lock:
                        free.append(ws)

            report.outcomes.extend(done[m.ident] for m in chosen if m.ident in done)
            todo = [m for m in chosen if m.ident not in done]
            if todo:
                print(f"  {len(chosen) - len(todo)} killed before (--resume), {len(todo)} to run",
                      flush=True)
            with concurrent.futures.ThreadPoolExecutor(args.workers) as pool:
                for i, out in enumerate(pool.map(job, todo), 1):
                    report.outcomes.append(out)
                    print(f"  [{i}/{len(todo)}] {out.status:9} {out.path}:{out.line} "
                          f"{out.original[:40]} -> {out.mutated[:40]} ({out.seconds:.0f} s)",
                          flush=True)
                    with lock:
                        dump()
    finally:
        for ws in spaces:
            ws.close()
        dump()
    print_report(reports)
    return 0


if __name__ == "__main__":
    sys.exit(main())
