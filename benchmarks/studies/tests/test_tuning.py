"""The tuning studies: grouped held-out folds, the decision rule, and a smoke run of each."""
import json

import pytest



def test_tune_corpora_smoke(sim_root, broad_sim, tmp_path, capsys):
    """Cross-corpus grouped held-out tuning on simulated ESE650 and BROAD roots: a report with every grid point,
    every held-out group, the decision per corpus, and its JSON beside it."""
    pytest.importorskip("vqf")
    from orientrack.benchmarks.studies import tune_corpora
    out = tmp_path / "t.md"
    assert tune_corpora.main(["--ese650", str(sim_root), "--broad", str(broad_sim), "--estimator", "ukf_bias",
                              "--grid", "acc_noise_m_s2=9.6,19.2", "--jobs", "1", "--out", str(out)]) == 0
    md = out.read_text()
    assert "acc_noise_m_s2=9.6" in md and "acc_noise_m_s2=19.2" in md and "| broad |" in md and "| ese650 |" in md
    res = json.loads(out.with_suffix(".json").read_text())
    assert len(res["folds"]) == 4 and res["chosen"]["acc_noise_m_s2"] in (9.6, 19.2)
    assert sorted(f["held_out"] for f in res["folds"]) == ["broad-sim_fast_rotation", "broad-sim_slow_rotation",
                                                            "ese650-1", "ese650-2"]
    assert set(res["decision"]["corpora"]) == {"broad", "ese650"} and "Decision:" in md
    assert tune_corpora.main(["--estimator", "ukf_bias", "--grid", "acc_noise_m_s2=9.6"]) == 2
    assert "give --ese650, --broad and/or --si" in capsys.readouterr().err


def test_tune_corpora_takes_a_folder_of_si_recordings(broad_sim, si_sim, tmp_path, capsys):
    """--si adds a user's recordings as a corpus of their own: its trials.json groups are folds, its row is in the
    report, and a folder that is not one is refused in one line."""
    pytest.importorskip("vqf")
    from orientrack.benchmarks.studies import tune_corpora
    out = tmp_path / "t.md"
    assert tune_corpora.main(["--broad", str(broad_sim), "--si", str(si_sim), "--estimator", "ukf", "--grid",
                              "acc_noise_m_s2=2,4", "--jobs", "1", "--out", str(out)]) == 0
    assert "| si |" in out.read_text() and "| broad |" in out.read_text()
    res = json.loads(out.with_suffix(".json").read_text())
    assert sorted(f["held_out"] for f in res["folds"]) == ["broad-sim_fast_rotation", "broad-sim_slow_rotation",
                                                            "si-all_trials+fast", "si-all_trials+slow"]
    assert tune_corpora.main(["--si", str(broad_sim), "--estimator", "ukf", "--grid", "acc_noise_m_s2=2"]) == 2
    assert "--si takes a folder of SI recordings" in capsys.readouterr().err


def test_fold_groups_hold_out_a_kind_of_motion():
    """BROAD trials group by their name without number and take; the magnet trials form one group each kind."""
    from orientrack.benchmarks.studies.tune_corpora import fold_group
    names = {"01_undisturbed_slow_rotation_A": "broad-undisturbed_slow_rotation",
             "04_undisturbed_slow_rotation_with_breaks_A": "broad-undisturbed_slow_rotation_with_breaks",
             "12_undisturbed_slow_translation_C": "broad-undisturbed_slow_translation",
             "28_disturbed_stationary_magnet_A": "broad-disturbed_stationary_magnet",
             "31_disturbed_stationary_magnet_D": "broad-disturbed_stationary_magnet",
             "32_disturbed_attached_magnet_1cm": "broad-disturbed_attached_magnet",
             "36_disturbed_attached_magnet_5cm": "broad-disturbed_attached_magnet"}
    assert {n: fold_group("broad", 1, n) for n in names} == names
    assert fold_group("ese650", 7) == "ese650-7"
    assert fold_group("si", 3, "03_arm_B", ["arm", "fast"]) == "si-arm+fast"
    assert fold_group("si", 3, "03_arm_B") == "si-arm"


def test_decision_needs_every_corpus_and_its_median_group():
    """A choice that wins by its mean on one group but ties on the rest does not change the default; one that
    lowers the median group on every corpus does."""
    from orientrack.benchmarks.studies.tune_corpora import decide

    def folds(corpus, held, base):
        return [{"corpus": corpus, "held_out_cost": h, "baseline_cost": b} for h, b in zip(held, base)]
    one_group = folds("a", [0.5, 1.0, 1.0], [1.0, 1.0, 1.0]) + folds("b", [0.9, 0.9, 0.9], [1.0, 1.0, 1.0])
    d = decide(one_group)
    assert d["corpora"]["b"]["win"] and not d["corpora"]["a"]["win"] and not d["change"]
    assert d["corpora"]["a"]["wins"] == 1 and d["corpora"]["a"]["median_diff"] == 0.0
    assert decide(folds("a", [0.5, 0.9, 1.0], [1.0, 1.0, 1.0]) + folds("b", [0.9, 0.8, 1.1], [1.0, 1.0, 1.0]))["change"]


def test_tune_corpora_on_a_local_dask_cluster(sim_root, tmp_path):
    pytest.importorskip("distributed")
    pytest.importorskip("vqf")
    from orientrack.benchmarks.studies import tune_corpora
    res = {}
    for how in ("", "dask://local"):
        out = tmp_path / f"t{len(how)}.md"
        assert tune_corpora.main(["--ese650", str(sim_root), "--estimator", "ukf_bias", "--grid",
                                  "acc_noise_m_s2=9.6,19.2", "--jobs", "1", "--executor", how, "--out", str(out)]) == 0
        res[how] = json.loads(out.with_suffix(".json").read_text())
    assert res[""]["folds"] == res["dask://local"]["folds"]


def test_track_hashes_tell_an_identical_run_from_a_changed_one(sim_root, broad_sim, tmp_path, capsys):
    """The hashes of a run compare identical with themselves, and a track that differs is named, exit 1."""
    import json
    from orientrack.benchmarks.studies import track_hashes
    args = ["--ese650", str(sim_root), "--broad", str(broad_sim), "--estimators", "gyro,ukf", "--jobs", "1"]
    h = tmp_path / "h.json"
    assert track_hashes.main([*args, "--out", str(h)]) == 0
    assert track_hashes.main([*args, "--compare", str(h)]) == 0
    assert "8 tracks of 4 recordings: bit-identical" in capsys.readouterr().out
    old = json.loads(h.read_text())
    assert old["broad-1"]["ukf"] != old["broad-2"]["ukf"]
    old["broad-2"]["ukf"] = old["broad-1"]["ukf"]  # as if broad-2's ukf track had moved
    h.write_text(json.dumps(old))
    assert track_hashes.main([*args, "--compare", str(h)]) == 1
    assert "1 differ: broad-2 ukf" in capsys.readouterr().out
