"""Every public name has a Google-style docstring: a one-line summary, then Args (each
parameter by name), Returns, and Raises where the function itself raises; a class names its
fields under Attributes (or its constructor's parameters under Args). The API pages of the docs
are rendered from these."""

import dataclasses
import inspect
import re

import pytest

import dajax

SECTION = re.compile(r"^(\w[\w ]*):\s*$", re.M)


def sections(doc: str) -> dict[str, str]:
    """Section title -> its body, for the Google-style sections of a docstring."""
    found = list(SECTION.finditer(doc))
    return {
        m.group(1): doc[m.end() : found[i + 1].start() if i + 1 < len(found) else len(doc)]
        for i, m in enumerate(found)
    }


def documented_names(body: str) -> set[str]:
    """The names an Args or Attributes section documents (``name:`` or ``name (type):``)."""
    return set(re.findall(r"^\s+\**(\w+)(?: \([^)]*\))?:", body, re.M))


def _parameters(fn) -> list[str]:
    try:
        signature = inspect.signature(fn)
    except (TypeError, ValueError):
        return []
    return [name for name in signature.parameters if name not in ("self", "cls")]


def _fields(cls) -> list[str]:
    if hasattr(cls, "_fields"):  # NamedTuple
        return list(cls._fields)
    if dataclasses.is_dataclass(cls):
        return [f.name for f in dataclasses.fields(cls)]
    return _parameters(cls.__init__) if "__init__" in vars(cls) else []


PUBLIC = sorted(
    name
    for name in dajax.__all__
    if inspect.isfunction(getattr(dajax, name)) or inspect.isclass(getattr(dajax, name))
)


def check(obj) -> list[str]:
    """What a public object's docstring lacks (empty when it is complete)."""
    doc = inspect.getdoc(obj) or ""
    problems = []
    lines = doc.splitlines()
    if not lines or not lines[0].strip():
        return ["no docstring"]
    if len(lines) > 1 and lines[1].strip():
        problems.append("the summary is more than one line")
    parts = sections(doc)
    if inspect.isclass(obj):
        if issubclass(obj, Warning | BaseException):
            return problems
        names = _fields(obj)
        body = parts.get("Attributes", "") + parts.get("Args", "")
        missing = [n for n in names if n not in documented_names(body)]
        if missing:
            problems.append(f"fields not under Attributes or Args: {missing}")
        return problems
    names = _parameters(obj)
    if names:
        missing = [n for n in names if n not in documented_names(parts.get("Args", ""))]
        if missing:
            problems.append(f"parameters not under Args: {missing}")
    returns_none = inspect.signature(obj).return_annotation in (None, "None")
    if not returns_none and "Returns" not in parts and "Yields" not in parts:
        problems.append("no Returns section")
    source = inspect.getsource(obj)
    if re.search(r"^\s+raise \w", source, re.M) and "Raises" not in parts:
        problems.append("raises, but has no Raises section")
    return problems


@pytest.mark.parametrize("name", PUBLIC)
def test_public_docstring_is_complete(name):
    assert check(getattr(dajax, name)) == []


def test_the_check_finds_what_a_docstring_lacks():
    def f(x, y):
        """Add.

        Args:
            x: one.
        """
        if x is None:
            raise ValueError(x)
        return x + y

    assert check(f) == [
        "parameters not under Args: ['y']",
        "no Returns section",
        "raises, but has no Raises section",
    ]

    def g(x, y) -> None:
        """Do it.

        Args:
            x: the first, in m.
            y (float): the second, in s.
        """

    assert check(g) == []
