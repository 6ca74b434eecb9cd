"""Shared test setup: the repository as package ``facerecon``, and the shared face data."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import _bootstrap  # noqa: E402  (registers the ``facerecon`` package)

SHARED_DATA = _bootstrap.SHARED_DATA
ICT_MODEL = SHARED_DATA / "ict_face_model" / "ict_face_model.npz"
SURREY_MODEL = SHARED_DATA / "surrey_face_model" / "sfm_shape_3448.npz"


@pytest.fixture(scope="session")
def ict_model_path():
    """Path of the ICT face model; the test is skipped on a clone without ../shared/data."""
    if not ICT_MODEL.exists():
        pytest.skip(f"shared face data not present: {ICT_MODEL}")
    return ICT_MODEL


@pytest.fixture(scope="session")
def surrey_model_path():
    if not SURREY_MODEL.exists():
        pytest.skip(f"shared face data not present: {SURREY_MODEL}")
    return SURREY_MODEL
