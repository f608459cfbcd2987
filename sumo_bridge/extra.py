"""The check that the application's packages make before importing anything of the traffic extra."""

from __future__ import annotations

import importlib.util


def require_extra(package: str, modules: tuple[str, ...]) -> None:
    """ImportError naming the missing modules when `package` is imported without the traffic
    extra (`pip install 'aifjax[traffic]'`); the core, `aifjax`, needs none of them."""
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        raise ImportError(
            f"{package} needs the traffic extra: pip install 'aifjax[traffic]' "
            f"(missing: {', '.join(missing)})"
        )
