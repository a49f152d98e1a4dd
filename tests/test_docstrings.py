"""Every parameter of the public API is documented (numpydoc), as python-control's
``control/tests/docstrings_test.py`` checks its own.

Public: the names a module exports (``__all__``, else those without a leading underscore) that
it defines itself, and their public methods; the command modules (:mod:`drumctl.commands`) are
the command line's, documented by ``--help``. A function or method must document each parameter
of its signature in the "Parameters" section of its docstring (``*args`` and ``**kwargs`` by
those names); a class its constructor's parameters under "Parameters" or, for a dataclass, its
fields under "Attributes".
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import re

import pytest

from test_import_graph import ROOT, modules

PUBLIC_MODULES = sorted(m for m in modules(ROOT) if not m.startswith("drumctl.commands"))


def documented(doc: str | None, section: str) -> set[str]:
    """The names a numpydoc section lists (``a, b : type`` lines at the section's indent)."""
    if not doc:
        return set()
    lines = inspect.cleandoc(doc).splitlines()
    heads = []
    for i, line in enumerate(lines[:-1]):
        if line.strip() != section or not re.fullmatch(r"-{3,}", lines[i + 1].strip()):
            continue
        indent = len(line) - len(line.lstrip())
        for entry in lines[i + 2:]:
            if not entry.strip():
                continue
            depth = len(entry) - len(entry.lstrip())
            if depth < indent:
                break
            if depth > indent:
                continue  # a description
            if re.fullmatch(r"-{3,}", entry.strip()):
                heads.pop()  # that was the title of the next section
                break
            heads.append(entry.strip())
    return {name.strip() for head in heads for name in head.split(" : ")[0].split(",")}


def signature_names(func, skip_first: bool) -> list[str]:
    try:
        sig = inspect.signature(func)
    except (TypeError, ValueError):  # a builtin or a numba dispatcher
        return []
    out = []
    for k, p in enumerate(sig.parameters.values()):
        if skip_first and k == 0:
            continue
        prefix = {p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "")
        out.append(prefix + p.name)
    return out


def missing(names, doc, *sections) -> list[str]:
    found = set().union(*(documented(doc, s) for s in sections))
    return [n for n in names if n not in found and n.lstrip("*") not in found]


def public_objects(module):
    names = getattr(module, "__all__", None)
    if names is None:
        names = [n for n in vars(module) if not n.startswith("_")]
    for name in names:
        obj = getattr(module, name)
        if (inspect.isfunction(obj) or inspect.isclass(obj)) and \
                getattr(obj, "__module__", None) == module.__name__:
            yield name, obj


def problems(module) -> list[str]:
    out = []
    for name, obj in public_objects(module):
        if inspect.isfunction(obj):
            gaps = missing(signature_names(obj, False), obj.__doc__, "Parameters")
            if gaps:
                out.append(f"{name}: {gaps}")
            continue
        if dataclasses.is_dataclass(obj):
            fields = [f.name for f in dataclasses.fields(obj) if f.init]
            gaps = missing(fields, obj.__doc__, "Attributes", "Parameters")
        else:
            init = obj.__dict__.get("__init__")
            names = signature_names(init, True) if init else []
            gaps = missing(names, obj.__doc__, "Parameters") if init else []
            if gaps and init.__doc__:
                gaps = missing(gaps, init.__doc__, "Parameters")
        if gaps:
            out.append(f"{name}: {gaps}")
        for mname, member in obj.__dict__.items():
            if mname.startswith("_"):
                continue
            func = member.__func__ if isinstance(member, (classmethod, staticmethod)) else member
            if not inspect.isfunction(func):
                continue  # properties and cached properties take no arguments
            skip = not isinstance(member, staticmethod)
            gaps = missing(signature_names(func, skip), func.__doc__, "Parameters")
            if gaps:
                out.append(f"{name}.{mname}: {gaps}")
    return out


def test_the_check_finds_an_undocumented_parameter():
    def f(a, b, *args, **kwargs):
        """Doc.

        Parameters
        ----------
        a, b : int
            Numbers.
        **kwargs
            More.

        Returns
        -------
        int
        """

    assert missing(signature_names(f, False), f.__doc__, "Parameters") == ["*args"]
    assert "Returns" not in documented(f.__doc__, "Parameters")


@pytest.mark.parametrize("name", PUBLIC_MODULES)
def test_public_parameters_are_documented(name):
    found = problems(importlib.import_module(name))
    assert not found, f"{name}: undocumented parameters: " + "; ".join(found)
