"""The paper-1d scenario and its command line, end to end."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from coopctrl import ConfigurationError
from coopctrl.cli import main
from coopctrl.config import load_config
from coopctrl.scenarios import Paper1DConfig, run_paper_1d


@pytest.fixture(scope="module")
def study():
    return run_paper_1d()


def test_the_papers_result(study):
    """Proposed: inside its bounds, converges to rho_inf (exact model); baseline does not."""
    m = {name: run.metrics for name, run in study.runs.items()}
    rho_inf = study.config.rho_inf
    for model in ("exact", "deviated"):
        assert m[f"proposed-{model}"]["max_abs_xi"] < 1.0
        assert m[f"kosuge-{model}"]["estimation_error_final"] > 20 * rho_inf
        assert m[f"kosuge-{model}"]["max_abs_xi"] > 1.0
    assert m["proposed-exact"]["estimation_error_final"] < rho_inf
    assert m["proposed-exact"]["tracking_error_final"] < (1 + study.config.c_follower) / 3 * rho_inf
    assert m["explicit-exact"]["estimation_error_final"] < 1e-9


def test_deviations_are_drawn_from_the_seed(study):
    d = study.deviations
    for key, value in d.items():
        dev = 0.05
        assert abs(abs(value - 1.0) - dev) < 1e-12, key
    again = run_paper_1d(Paper1DConfig(duration=0.1))
    assert again.deviations == d


def test_outputs(tmp_path, study):
    study.write(tmp_path)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(
        [f"{e}-{m}.csv" for e in ("proposed", "kosuge", "explicit") for m in ("exact", "deviated")]
        + [
            "metrics.json",
            "fig6_estimation_error.png",
            "fig7_tracking_error.png",
            "fig8_control_inputs.png",
            "fig9_interaction_forces.png",
        ]
    )
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    keys = {
        "max_abs_xi",
        "estimation_error_final",
        "tracking_error_final",
        "peak_control_leader",
        "peak_control_follower",
        "peak_force_leader",
        "peak_force_follower",
    }
    assert set(metrics["runs"]) == set(study.runs)
    for run in metrics["runs"].values():
        assert keys <= set(run)
    with open(tmp_path / "proposed-exact.csv") as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["t", "x_o", "x_dl", "x_df", "e", "rho", "U_l", "U_f", "F_l", "F_f"]
    table = np.array(rows[1:], dtype=float)
    assert table.shape == (2001, 10)  # csv_every = 10: 100 Hz of the 1 kHz run
    assert np.allclose(np.diff(table[:, 0]), 0.01)
    xi_csv = np.max(np.abs(table[:, 4]) / table[:, 5])
    xi = metrics["runs"]["proposed-exact"]["max_abs_xi"]  # from every step
    assert xi_csv <= xi * (1 + 1e-9) and xi_csv == pytest.approx(xi, rel=1e-2)


def test_cli_end_to_end(tmp_path, capsys):
    cfg = tmp_path / "short.toml"
    cfg.write_text("duration = 2.0\namplitude = 0.3\n")
    out = tmp_path / "out"
    assert main(["paper-1d", "--out", str(out), "--config", str(cfg)]) == 0
    printed = capsys.readouterr().out
    assert "proposed-exact" in printed and "max|e/rho|" in printed
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["config"]["duration"] == 2.0
    assert len(list(out.glob("*.png"))) == 4


BAD_CONFIGS = [
    ("bogus = 1", "bogus"),
    ('dt = "fast"', "dt"),
    ("duration = nan", "duration"),
    ("dt = 0.0", "dt"),
    ("duration = -1.0", "duration"),
    ("D = 0.0", "D"),
    ("K = -1.0", "K"),
    ("k = 0", "k"),
    ("m_object = 0.0", "m_object"),
    ("m_leader = -2.0", "m_leader"),
    ("c_leader = 1.0", "c_leader"),
    ("c_leader = 0.0", "c_leader"),
    ("rho_inf = 0.0", "rho_inf"),
    ("rho_inf = 0.6", "rho_inf"),
    ("seed = 1.5", "seed"),
    ("s = inf", "s"),
    ("dt = 2.0\nduration = 1.0", "dt"),
    ("this is not toml", "TOML"),
]


@pytest.mark.parametrize(("text", "key"), BAD_CONFIGS)
def test_bad_config_exits_2_with_one_line_and_writes_nothing(tmp_path, text, key):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text + "\n")
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "coopctrl.cli", "paper-1d", "--out", str(out), "--config", str(cfg)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert key in lines[0]
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_missing_config_file_and_bad_arguments(tmp_path, capsys):
    assert main(["paper-1d", "--out", str(tmp_path / "o"), "--config", "/nonexistent.toml"]) == 2
    assert "cannot read" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["paper-1d"])
    assert exc.value.code == 2


def test_config_api_names_the_key():
    with pytest.raises(ConfigurationError, match=r"^rho_inf"):
        load_config(Paper1DConfig, {"rho_inf": 1.0})
    cfg = load_config(Paper1DConfig, {"duration": 20})  # an int where a float is expected
    assert cfg.duration == 20.0 and isinstance(cfg.duration, float)
    assert math.isclose(cfg.c_follower, 0.5)


def test_a_list_key_reads_back_and_bad_lists_name_the_key(tmp_path):
    """``internal_wrench`` (a TOML array): what ``config_toml`` writes loads back equal; a wrong
    length, a non-number, NaN, or a squeeze beside it are refused naming the key."""
    from coopctrl.config import config_toml
    from coopctrl.scenarios.youbots3d import Youbots3DConfig, squeeze_setpoint, team_constants

    grasps = team_constants(Youbots3DConfig()).grasps
    F_hat = tuple(squeeze_setpoint(grasps, 2.5))
    cfg = Youbots3DConfig(internal_wrench=F_hat)
    path = tmp_path / "c.toml"
    path.write_text(config_toml({"internal_wrench": F_hat, "hold": 2}))
    back = load_config(Youbots3DConfig, path)
    assert back.internal_wrench == F_hat and back.hold == 2.0
    # the same setpoint as the squeeze it came from, in the controllers' constants
    np.testing.assert_array_equal(
        team_constants(cfg).internal_wrench,
        team_constants(Youbots3DConfig(squeeze=2.5)).internal_wrench,
    )
    for bad, key in (([1.0, 2.0], "internal_wrench"), (["a"] * 12, "internal_wrench"),
                     ([float("nan")] * 12, "internal_wrench")):  # fmt: skip
        with pytest.raises(ConfigurationError, match=rf"^{key}"):
            load_config(Youbots3DConfig, {"internal_wrench": bad})
    with pytest.raises(ConfigurationError, match="squeeze, internal_wrench"):
        load_config(Youbots3DConfig, {"internal_wrench": list(F_hat), "squeeze": 1.0})


def test_a_lost_sensor_stops_the_1d_run_and_absurd_settings_are_refused(tmp_path, capsys):
    """Issue 23: 2000 of 2001 readings lost ran to exit 0; a 1e300 m amplitude and a 1e-300 kg
    object were accepted."""
    from coopctrl.cli import main

    config = tmp_path / "c.toml"
    config.write_text("force_dropout_rate = 0.99999\nduration = 2.0\n")
    assert main(["paper-1d", "--config", str(config), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "force readings were lost for" in err and "the run stops" in err
    for key, value in (("amplitude", "1e300"), ("m_object", "1e-300"), ("m_leader", "1e9"),
                       ("omega", "1e6"), ("offset", "-1e9")):  # fmt: skip
        config.write_text(f"{key} = {value}\n")
        assert main(["paper-1d", "--config", str(config), "--out", str(tmp_path / "o")]) == 2
        assert f"{key}: must be in" in capsys.readouterr().err
    config.write_text("force_dropout_rate = 0.05\nduration = 2.0\n")  # occasional losses run
    assert main(["paper-1d", "--config", str(config), "--out", str(tmp_path / "o"),
                 "--quiet"]) == 0  # fmt: skip


def test_a_run_whose_process_dies_or_fails_ends_the_study_and_leaves_no_process(monkeypatch):
    """The runs in worker processes: a worker that dies without a result is an error naming
    the run and its exit code, a run that raises raises its error in the parent, and either
    way no worker is left running (the pool used before hung in CI after a failed run)."""
    import multiprocessing
    import os

    from coopctrl import CoopCtrlError
    from coopctrl.scenarios import paper1d

    cfg = paper1d.Paper1DConfig(duration=0.2)
    monkeypatch.setattr(paper1d, "_run_one", lambda *args: os._exit(3))
    with pytest.raises(CoopCtrlError, match=r"run's process ended without a result \(exit code 3"):
        paper1d.run_paper_1d(cfg, workers=2)
    assert multiprocessing.active_children() == []

    def fail(cfg, estimator, model, dev):
        raise ConfigurationError(f"{estimator} {model}: refused")

    monkeypatch.setattr(paper1d, "_run_one", fail)
    with pytest.raises(ConfigurationError, match="refused"):
        paper1d.run_paper_1d(cfg, workers=2)
    assert multiprocessing.active_children() == []
