from pathlib import Path

import numpy as np
import pytest

from orientrack.benchmarks import sim

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ese650"
SHORT = sim.SimSpec(duration_s=20.0, rest_windows=((12.0, 1.5),))


def require_shared():
    if not (SHARED / "imu" / "imuRaw1.mat").is_file():
        pytest.skip(f"real ESE650 data not found at {SHARED} (../shared/data/ese650 beside the project)")
    return SHARED


@pytest.fixture(scope="session")
def shared_root():
    return require_shared()


@pytest.fixture(scope="session")
def sim_root(tmp_path_factory):
    """Two short simulated datasets in ESE650 format."""
    root = tmp_path_factory.mktemp("sim")
    sim.generate(root, n_datasets=2, seed=7, spec=SHORT)
    return root


@pytest.fixture(scope="session")
def clean_sim():
    """Noiseless simulated truth and SI samples (no calibration error)."""
    spec = SHORT.clean()
    _, _, _, _, truth = sim.simulate(spec, seed=3)
    return truth


def imu_from_truth(truth, name="sim"):
    from orientrack.data.model import ImuSeq
    return ImuSeq(t_s=truth.t_s, sample_timing="start", gyr_rad_s=truth.gyr_rad_s + truth.gyr_bias_rad_s, acc_m_s2=truth.acc_m_s2, name=name)


def track_from_truth(truth):
    from orientrack.data.model import Track
    return Track(t_s=truth.t_s, quat_wxyz=truth.quat_wxyz, name="truth")


def max_err_deg(a, b):
    from orientrack.data import quat
    return float(np.degrees(quat.angle(quat.mul(a, quat.conj(b))).max()))


CASES = {"readers": 0, "commands": 0}


def pytest_terminal_summary(terminalreporter):
    if CASES["readers"] or CASES["commands"]:
        terminalreporter.write_line(f"malformed-input cases run: {CASES['readers']} reader cases, "
                                    f"{CASES['commands']} command cases")
