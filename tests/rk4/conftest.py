import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("POLEWATCH_SHARED", ROOT.parent / "shared")) / "data" / "measured" / "rk4"


@pytest.fixture(scope="session")
def rk4_data() -> Path:
    if not (DATA / "runup_1x.csv").is_file():
        pytest.skip(f"RK-4 data not found at {DATA} (set POLEWATCH_SHARED)")
    return DATA


@pytest.fixture(scope="session")
def measured_bode(rk4_data):
    from service.diagnosis.bode.diagnose import diagnose_bode
    from service.diagnosis.bode.io import read_bode

    rpm, H, _ = read_bode(rk4_data / "runup_1x.csv")
    return diagnose_bode(rpm, H, "rk4")
