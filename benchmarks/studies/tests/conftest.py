"""Simulated data roots for the studies' tests."""
import pytest

from orientrack.benchmarks import sim


@pytest.fixture(scope="session")
def sim_root(tmp_path_factory):
    """Two short simulated datasets in ESE650 format."""
    root = tmp_path_factory.mktemp("sim")
    sim.generate(root, n_datasets=2, seed=7, spec=sim.SimSpec(duration_s=20.0, rest_windows=((12.0, 1.5),)))
    return root


@pytest.fixture(scope="session")
def broad_sim(tmp_path_factory):
    """Two short simulated trials in BROAD format with a trials.json."""
    return sim.generate_broad(tmp_path_factory.mktemp("broad"), n_trials=2, seed=5)


@pytest.fixture(scope="session")
def si_sim(tmp_path_factory):
    """broad_sim's two trials as a user's SI recordings, each NN_name.csv with its NN_name.truth.csv."""
    return sim.generate_si(tmp_path_factory.mktemp("si"), n_trials=2, seed=5)
