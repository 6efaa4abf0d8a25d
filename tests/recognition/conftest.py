"""Recognition tests read the shared measured data; they skip, saying why, when it is absent."""
from __future__ import annotations

import pytest

from service.recognition.data import load_cwru, load_wuhan, measured_dir


def _need(sub: str):
    folder = measured_dir() / sub
    if not folder.is_dir() or not any(folder.glob("*.npz")):
        pytest.skip(f"shared measured data not found at {folder} (set POLEWATCH_SHARED to the shared root)")
    return folder


@pytest.fixture(scope="session")
def cwru_records():
    return load_cwru(_need("cwru"))


@pytest.fixture(scope="session")
def wuhan_records():
    return load_wuhan(_need("wuhan"))


@pytest.fixture(scope="session")
def cwru_dir():
    return _need("cwru")


@pytest.fixture(scope="session")
def wuhan_dir():
    return _need("wuhan")
