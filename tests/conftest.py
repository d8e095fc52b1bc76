"""Shared fixtures: the real ETH/UCY recordings that live outside the repository."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

#: The shared recordings, beside the repository: ../shared/data/eth_ucy/ (never copied in).
ETH_UCY_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "eth_ucy"


@pytest.fixture(scope="session")
def eth_ucy_dir() -> Path:
    """The folder holding hotel/, zara01/ and zara02/; skips the test when it is absent."""
    if not ETH_UCY_DIR.is_dir():
        pytest.skip(f"shared ETH/UCY recordings not found at {ETH_UCY_DIR}")
    return ETH_UCY_DIR


@pytest.fixture(scope="session")
def eth_ucy_scene(eth_ucy_dir: Path) -> Callable[[str], Path]:
    """``eth_ucy_scene("hotel")`` is that scene's obsmat.txt; skips when the file is absent."""

    def locate(scene: str) -> Path:
        path = eth_ucy_dir / scene / "obsmat.txt"
        if not path.is_file():
            pytest.skip(f"shared recording {scene!r} not found at {path}")
        return path

    return locate
