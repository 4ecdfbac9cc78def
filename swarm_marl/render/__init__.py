"""Rendering as a function of state (matplotlib, imported lazily: ``pip install 'swarm-marl[render]'``)."""

from __future__ import annotations

__all__ = ["SwarmRenderer", "require_matplotlib"]


def require_matplotlib():
    """Import matplotlib with the non-interactive backend unless a display backend is set."""
    try:
        import matplotlib
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise ImportError("rendering needs matplotlib: pip install 'swarm-marl[render]'") from exc
    return matplotlib


def __getattr__(name):
    if name == "SwarmRenderer":
        from swarm_marl.render.frame import SwarmRenderer

        return SwarmRenderer
    raise AttributeError(name)
