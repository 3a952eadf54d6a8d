"""bench and the tuners run their jobs on the local pool or on a dask.distributed cluster's executor, alike."""
import json

import pytest

from orientrack.benchmarks.cli import bench_main
from orientrack.benchmarks.executor import executor
from orientrack.data.model import InputError


def _square(x):
    return x * x


def test_executor_specs():
    with executor("", 1) as ex:
        assert list(ex.map(_square, [1, 2, 3])) == [1, 4, 9]
    with pytest.raises(InputError, match="use dask://HOST:PORT, dask://local"):
        with executor("spark://x", 2):
            pass


def test_bench_on_a_local_dask_cluster_equals_the_local_pool(sim_root, tmp_path):
    """The same datasets and estimators through an in-process dask cluster give byte-identical tracks."""
    pytest.importorskip("distributed")
    args = ["--datasets", "1,2", "--data-root", str(sim_root), "--estimators", "gyro,ukf_bias", "--no-plots"]
    assert bench_main(args + ["--out", str(tmp_path / "pool"), "--jobs", "2"]) == 0
    assert bench_main(args + ["--out", str(tmp_path / "dask"), "--executor", "dask://local", "--jobs", "2"]) == 0
    for run in ("1-gyro", "1-ukf_bias", "2-gyro", "2-ukf_bias"):
        assert (tmp_path / "pool" / "runs" / run / "track.tum").read_bytes() == \
            (tmp_path / "dask" / "runs" / run / "track.tum").read_bytes()
    assert json.loads((tmp_path / "dask" / "info.json").read_text())["inputs"]


def test_unreachable_scheduler_is_one_line(sim_root, tmp_path, capsys):
    pytest.importorskip("distributed")
    assert bench_main(["--datasets", "1", "--data-root", str(sim_root), "--estimators", "gyro", "--no-plots",
                       "--executor", "dask://127.0.0.1:1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot reach the dask scheduler" in err[0]
    assert not (tmp_path / "o").exists()
