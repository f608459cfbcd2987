"""The aifjax API reference, generated from the docstrings: `python -m benchmarks.api_docs`.

Writes docs/api.md: for every public module of aifjax (its docstring), every public function and
class defined there (signature, docstring; a NamedTuple's fields, a dataclass's defaults), in
source order. ``--check`` writes nothing and exits 1 when docs/api.md is stale (the test
``tests/aifjax/test_api_docs.py`` runs the same comparison).
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import pkgutil
import re
import sys
from collections.abc import Sequence
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "docs" / "api.md"
HEADER = (
    "# aifjax API reference\n\n"
    "Generated from the docstrings by `python -m benchmarks.api_docs` (do not edit by hand; "
    "a test fails when this page is stale). The concepts are in [core](core.md), "
    "[model](model.md), [act](act.md); moving from pymdp: [from-pymdp](from-pymdp.md).\n"
)


# a field line of a class body: name: annotation  # comment
_FIELD = re.compile(r"^    (\w+): ([^#\n=]+?)(?: = [^#\n]+)?(?:  # ([^\n]*))?$", re.M)


def _default(x: object) -> str:
    # names, not reprs, for functions and classes: a repr holds a memory address
    if callable(x) and hasattr(x, "__qualname__"):
        return x.__qualname__
    return repr(x)


def _signature(obj: object) -> str:
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return "(...)"
    parts, star = [], False
    for p in sig.parameters.values():
        if p.kind is p.KEYWORD_ONLY and not star:
            parts.append("*")
            star = True
        text = {p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "") + p.name
        star = star or p.kind is p.VAR_POSITIONAL
        if p.annotation is not p.empty:
            ann = p.annotation if isinstance(p.annotation, str) else _default(p.annotation)
            text += f": {ann}"
        if p.default is not p.empty:
            text += f" = {_default(p.default)}"
        parts.append(text)
    ret = sig.return_annotation
    arrow = "" if ret is sig.empty else f" -> {ret if isinstance(ret, str) else _default(ret)}"
    return f"({', '.join(parts)}){arrow}"


def _line(obj: object) -> int:
    try:
        return inspect.getsourcelines(obj)[1]
    except (OSError, TypeError):
        return 10**9


def _entry(name: str, obj: object) -> str:
    doc = inspect.getdoc(obj) or "(no docstring)"
    if inspect.isclass(obj) and hasattr(obj, "_fields"):  # a NamedTuple: its fields as written
        if doc.startswith(f"{name}("):  # the generated docstring says nothing
            doc = "(no docstring)"
        rows = {m[0]: (m[1], m[2]) for m in _FIELD.findall(inspect.getsource(obj))}
        fields = "\n".join(
            f"- `{f}: {rows[f][0].strip()}`" + (f" {rows[f][1].strip()}" if rows[f][1] else "")
            if f in rows
            else f"- `{f}`"
            for f in obj._fields
        )
        return f"### class `{name}` (NamedTuple)\n\n{doc}\n\nFields:\n\n{fields}\n"
    kind = "class " if inspect.isclass(obj) else ""
    return f"### {kind}`{name}{_signature(obj)}`\n\n{doc}\n"


def render() -> str:
    """The page's text, from the installed aifjax's docstrings."""
    import aifjax

    out = [HEADER, "## `aifjax` (top level)\n", inspect.getdoc(aifjax) or "", ""]
    out.append("Exports: " + ", ".join(f"`{n}`" for n in sorted(aifjax.__all__)) + "\n")
    names = sorted(m.name for m in pkgutil.iter_modules(aifjax.__path__) if m.name[0] != "_")
    for mod_name in names:
        mod = importlib.import_module(f"aifjax.{mod_name}")
        out.append(f"## `aifjax.{mod_name}`\n\n{inspect.getdoc(mod) or ''}\n")
        members = [
            (n, o)
            for n, o in vars(mod).items()
            if not n.startswith("_")
            and (inspect.isfunction(o) or inspect.isclass(o))
            and getattr(o, "__module__", None) == mod.__name__
        ]
        for n, o in sorted(members, key=lambda m: (_line(m[1]), m[0])):
            out.append(_entry(n, o))
    return "\n".join(out).rstrip() + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if docs/api.md is stale")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        stale = not OUT.exists() or OUT.read_text() != text
        print(f"{OUT.name}: {'stale' if stale else 'up to date'}")
        return int(stale)
    OUT.write_text(text)
    print(f"wrote {OUT} ({len(text.splitlines())} lines)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
