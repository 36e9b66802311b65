"""Backends found by name through the ``cell.backends`` entry-point group.

A backend is a callable ``make_backend(config: CellSettings) -> CellHardware``. A hardware
package registers one in its own pyproject and is then selected by ``backend = "NAME"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Protocol

from robots.errors import BackendNotFoundError

if TYPE_CHECKING:
    from robots.hal import CellHardware
    from robots.settings import CellSettings

GROUP = "cell.backends"


class BackendFactory(Protocol):
    def __call__(self, config: CellSettings) -> CellHardware: ...


@dataclass(frozen=True)
class BackendInfo:
    name: str
    target: str  # module:attr
    package: str
    version: str


def installed_backends() -> list[BackendInfo]:
    out = []
    for ep in entry_points(group=GROUP):
        dist = getattr(ep, "dist", None)
        out.append(
            BackendInfo(
                name=ep.name,
                target=ep.value,
                package=dist.name if dist else "?",
                version=dist.version if dist else "?",
            )
        )
    return sorted(out, key=lambda b: b.name)


def load_backend(name: str) -> BackendFactory:
    eps = {ep.name: ep for ep in entry_points(group=GROUP)}
    if name not in eps:
        known = ", ".join(sorted(eps)) or "none"
        raise BackendNotFoundError(f"unknown backend {name!r}; installed backends: {known}")
    try:
        return eps[name].load()
    except Exception as exc:  # a broken plug-in must not look like a missing one
        raise BackendNotFoundError(f"backend {name!r} ({eps[name].value}) failed to load: {exc}") from exc


def make_cell(config: CellSettings) -> CellHardware:
    """The backend's cell, checked (``robots.cell_check``): the HAL's types and specs that can
    bound a motion, or a SetupError naming the backend."""
    from robots.cell_check import make_checked

    return make_checked(load_backend(config.backend), config, config.backend)
