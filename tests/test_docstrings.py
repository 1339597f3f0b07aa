"""numpydoc sections on the public API: every public function, class and method defined in a
public module of ergocover has a docstring, a ``Parameters`` section naming each of its
parameters, and a ``Returns`` (or, for generators, ``Yields``) section when it returns a value."""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil
import re
import sys
from collections.abc import Callable, Iterator
from types import ModuleType

import pytest

import ergocover

_ITEM = re.compile(r"^(\*{0,2}\w+)\s*(?::.*)?$")
_NO_VALUE = {"None", "NoReturn", "Never"}
_GENERATOR = re.compile(r"^(Iterator|Generator|Iterable)\b")


def public_modules() -> list[str]:
    """Every module of ergocover whose dotted name has no ``_private`` part."""
    names = [ergocover.__name__]
    for info in pkgutil.walk_packages(ergocover.__path__, prefix="ergocover."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return sorted(names)


def _section(doc: str, title: str) -> list[str] | None:
    """The lines of a numpydoc section, or ``None`` without one."""
    lines = [ln.rstrip() for ln in doc.splitlines()] + [""]
    underline = re.compile(r"^\s*-{3,}$")
    for i in range(len(lines) - 1):
        if lines[i].strip() == title and underline.match(lines[i + 1]):
            body = []
            for j in range(i + 2, len(lines) - 1):
                if underline.match(lines[j + 1]):
                    break  # lines[j] is the next section's title
                body.append(lines[j])
            return body
    return None


def _documented_names(body: list[str]) -> set[str]:
    """Parameter names at the section's own indentation (``a, b : float`` names both)."""
    indent = min((len(ln) - len(ln.lstrip()) for ln in body if ln.strip()), default=0)
    names: set[str] = set()
    for line in body:
        if line.strip() and len(line) - len(line.lstrip()) == indent:
            head = line.strip().split(" : ")[0]
            for part in head.split(","):
                m = _ITEM.match(part.strip())
                if m:
                    names.add(m.group(1).lstrip("*"))
    return names


def _documented(obj: object, is_class: bool) -> set[str] | None:
    """Names in the ``Parameters`` section of ``obj``'s docstring, and for a class also in its
    ergocover base classes' (a subclass may inherit its parameters); ``None`` without one."""
    docs = [inspect.getdoc(obj)]
    if is_class:
        docs += [b.__doc__ for b in inspect.getmro(obj)[1:] if _in_package(b)]  # type: ignore[arg-type]
    bodies = [_section(inspect.cleandoc(d), "Parameters") for d in docs if d]
    found = [b for b in bodies if b is not None]
    return set().union(*map(_documented_names, found)) if found else None


def _in_package(obj: object) -> bool:
    return str(getattr(obj, "__module__", "")).split(".")[0] == ergocover.__name__


def _own_init(cls: type) -> bool:
    """Whether the class (or an ergocover base) defines its constructor, so its parameters are
    ours to document (not those of ``object``, ``Exception`` or a pydantic model)."""
    for base in inspect.getmro(cls):
        if _in_package(base) and (
            "__init__" in vars(base) or "__new__" in vars(base) or dataclasses.is_dataclass(base)
        ):
            return True
    return False


def _problems(obj: Callable[..., object], qualname: str, *, is_class: bool = False) -> list[str]:
    """What is missing from the docstring of one function, method or class."""
    doc = inspect.getdoc(obj)  # a method without a docstring inherits its base's
    if not doc:
        return [f"{qualname}: no docstring"]
    if is_class and getattr(obj, "_is_protocol", False):
        return []  # a Protocol has no constructor; its methods are checked one by one
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):  # no signature to compare with
        return []
    out = []
    # ``_name`` parameters are placeholders an interface imposes (ruff ARG): nothing to document
    params = [
        name for name in sig.parameters if name not in ("self", "cls") and not name.startswith("_")
    ]
    if is_class and not _own_init(obj):  # type: ignore[arg-type]
        params = []
    if params:
        documented = _documented(obj, is_class)
        if documented is None:
            out.append(f"{qualname}: no Parameters section")
        elif missing := [name for name in params if name not in documented]:
            out.append(f"{qualname}: Parameters does not name {', '.join(missing)}")
    ret = sig.return_annotation
    if not is_class and ret is not inspect.Signature.empty and ret is not None:
        text = ret if isinstance(ret, str) else getattr(ret, "__name__", repr(ret))
        if text not in _NO_VALUE:
            title = "Yields" if _GENERATOR.match(text) else "Returns"
            if _section(inspect.cleandoc(doc), title) is None:
                out.append(f"{qualname}: no {title} section")
    return out


def _members(module: ModuleType) -> Iterator[tuple[str, Callable[..., object], bool]]:
    """(qualified name, object, is_class) for each public callable the module defines."""
    for name, obj in sorted(vars(module).items()):
        if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
            continue
        if inspect.isclass(obj):
            yield f"{module.__name__}.{name}", obj, True
            for mname, member in sorted(vars(obj).items()):
                if isinstance(member, staticmethod | classmethod):
                    member = member.__func__
                if not mname.startswith("_") and inspect.isfunction(member):
                    yield f"{module.__name__}.{name}.{mname}", member, False
        elif inspect.isfunction(obj):
            yield f"{module.__name__}.{name}", obj, False


def module_problems(name: str) -> list[str]:
    """Every missing docstring or section of the public callables in module ``name``."""
    return _module_problems(importlib.import_module(name))


def _module_problems(module: ModuleType) -> list[str]:
    return [
        p for q, obj, is_class in _members(module) for p in _problems(obj, q, is_class=is_class)
    ]


@pytest.mark.parametrize("name", public_modules())
def test_public_callables_have_numpydoc_sections(name: str) -> None:
    problems = module_problems(name)
    assert not problems, "\n".join(problems)


_SAMPLE = '''
from dataclasses import dataclass


def good(a: int, b: int = 0) -> int:
    """Sum.

    Parameters
    ----------
    a, b
        Terms.

    Returns
    -------
    int
        ``a + b``.
    """
    return a + b


def no_doc() -> None:
    pass


def half(a: int, b: int) -> int:
    """Half documented.

    Parameters
    ----------
    a
        Only this one.
    """
    return a


def placeholder(_t: float) -> None:
    """Takes a time it does not need."""


def gen(n: int) -> Iterator[int]:
    """Counts.

    Parameters
    ----------
    n
        Up to.
    """
    yield from range(n)


@dataclass
class Base:
    """A base.

    Parameters
    ----------
    x
        The x.
    """

    x: int = 0

    def value(self) -> int:
        """The value, without a Returns section."""
        return self.x


@dataclass
class Child(Base):
    """Inherits its parameter."""


class Plain:
    """No constructor of its own: nothing to document."""
'''


def test_checker_finds_what_is_missing(monkeypatch: pytest.MonkeyPatch) -> None:
    module = ModuleType("ergocover._docstring_sample")
    monkeypatch.setitem(sys.modules, module.__name__, module)  # dataclasses look it up
    module.__dict__["Iterator"] = Iterator
    exec(compile(_SAMPLE, "<sample>", "exec"), module.__dict__)
    found = [p.removeprefix(module.__name__ + ".") for p in _module_problems(module)]
    assert sorted(found) == [
        "Base.value: no Returns section",
        "gen: no Yields section",
        "half: Parameters does not name b",
        "half: no Returns section",
        "no_doc: no docstring",
    ]


def test_every_package_docstring_names_its_modules() -> None:
    packages = [
        m.name
        for m in pkgutil.walk_packages(ergocover.__path__, "ergocover.")
        if m.ispkg and not m.name.endswith(".builtin")
    ]
    missing = []
    for name in ["ergocover", *packages]:
        pkg = importlib.import_module(name)
        doc = pkg.__doc__ or ""
        for mod in pkgutil.iter_modules(pkg.__path__):
            if mod.name != "__main__" and mod.name not in doc:
                missing.append(f"{name}.{mod.name}")
    assert not missing, f"modules not named in their package's docstring: {missing}"
