# SPDX-License-Identifier: BSD-3-Clause
"""The type stub ``shearcast/_native.pyi`` against the compiled module: the same functions,
classes, members and parameter names both ways, and attributes writable exactly where the
stub says so (mypy --strict trusts the stub, so a stale one hides real errors)."""

from __future__ import annotations

import ast
import inspect
import re
from pathlib import Path
from typing import Any

import pytest

import shearcast
from shearcast import _native

STUB = Path(shearcast.__file__).with_name("_native.pyi")


def _stub() -> ast.Module:
    return ast.parse(STUB.read_text(encoding="utf-8"))


def _public(names: Any) -> set[str]:
    return {n for n in names if not n.startswith("_")}


def _stub_members(cls: ast.ClassDef) -> dict[str, ast.AST]:
    members: dict[str, ast.AST] = {}
    for node in cls.body:
        if isinstance(node, ast.FunctionDef):
            members[node.name] = node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            members[node.target.id] = node
    return members


def _split_top_level(text: str) -> list[str]:
    """Split a parameter list at the commas outside brackets and quotes."""
    parts, depth, quote, start = [], 0, "", 0
    for n, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:n])
            start = n + 1
    parts.append(text[start:])
    return [p.strip() for p in parts if p.strip()]


def _compiled_params(obj: Any, name: str) -> list[str]:
    """Parameter names (``*`` for keyword-only) from pybind11's signature line."""
    doc = (obj.__doc__ or "").strip()
    m = re.match(rf"{re.escape(name)}\((.*?)\) -> ", doc.splitlines()[0] if doc else "")
    assert m, f"{name}: no pybind11 signature in its docstring: {doc[:80]!r}"
    names = [p.split(":")[0].split("=")[0].strip() for p in _split_top_level(m.group(1))]
    return [n for n in names if n != "self"]


def _stub_params(fn: ast.FunctionDef) -> list[str]:
    a = fn.args
    names = [x.arg for x in a.posonlyargs + a.args]
    if a.kwonlyargs:
        names += ["*"] + [x.arg for x in a.kwonlyargs]
    return [n for n in names if n != "self"]


def test_module_names_match() -> None:
    stub = {
        n.name
        for n in _stub().body
        if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and not n.name.startswith("_")
    }
    compiled = _public(dir(_native))
    assert stub - compiled == set(), "in the stub but not in shearcast._native"
    assert compiled - stub == set(), "in shearcast._native but not in the stub"


def test_no_catch_all_getattr() -> None:
    # A module __getattr__ in the stub would let mypy accept any misspelt native name.
    assert not any(isinstance(n, ast.FunctionDef) and n.name == "__getattr__" for n in _stub().body)


CLASSES = [n for n in _stub().body if isinstance(n, ast.ClassDef)]


@pytest.mark.parametrize("cls", CLASSES, ids=[c.name for c in CLASSES])
def test_class_members_match(cls: ast.ClassDef) -> None:
    native_cls = getattr(_native, cls.name)
    stub = _stub_members(cls)
    compiled = _public(vars(native_cls))
    assert _public(stub) - compiled == set(), f"{cls.name}: in the stub only"
    assert compiled - _public(stub) == set(), f"{cls.name}: compiled only"
    for name, node in stub.items():
        if name.startswith("_") and name != "__init__":
            continue
        member = inspect.getattr_static(native_cls, name)
        is_property = isinstance(node, ast.AnnAssign) or (
            isinstance(node, ast.FunctionDef)
            and any(isinstance(d, ast.Name) and d.id == "property" for d in node.decorator_list)
        )
        if is_property:
            assert isinstance(member, property), f"{cls.name}.{name} is not a property"
            writable = isinstance(node, ast.AnnAssign)
            assert (member.fset is not None) == writable, (
                f"{cls.name}.{name}: the stub says {'writable' if writable else 'read-only'}"
            )
        else:
            assert isinstance(node, ast.FunctionDef)
            static = any(
                isinstance(d, ast.Name) and d.id == "staticmethod" for d in node.decorator_list
            )
            assert isinstance(member, staticmethod) == static, (
                f"{cls.name}.{name}: the stub says {'static' if static else 'a method'}"
            )
            if static:
                member = member.__func__
            assert _stub_params(node) == _compiled_params(member, name), f"{cls.name}.{name}"


def test_function_parameters_match() -> None:
    for node in _stub().body:
        if isinstance(node, ast.FunctionDef) and not node.name.startswith("_"):
            fn = getattr(_native, node.name)
            assert _stub_params(node) == _compiled_params(fn, node.name), node.name
