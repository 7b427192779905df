"""The weights shipped in the package: BoltLite trained on the five synthetic bolt categories."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

SHIPPED = "boltlite_bolts5.pt"


def shipped_weights() -> Path:
    return Path(str(resources.files("pickfsm.detection") / "weights" / SHIPPED))
