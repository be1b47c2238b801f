import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from ptnet.tasks.sweep import SWEEPS, sweep_name, sweep_overrides, wandb_destination
from ptnet.tasks.sweep import main as sweep_main
from ptnet.tasks.train import run as train
from ptnet.tools.sweep_report import collect_runs, matching_fraction, write_report


def fake_run(
    root: Path,
    name: str,
    model: str,
    modes,
    fraction: float,
    seed: int,
    metrics: dict[str, float],
    interaction: bool = False,
    leader_cap: bool = False,
) -> None:
    run_dir = root / name
    (run_dir / ".hydra").mkdir(parents=True)
    model_cfg = {"name": model} | ({"temporal_modes": modes} if modes else {})
    model_cfg |= {"leader_cap": {"enabled": leader_cap}} if model == "ptnet" else {}
    data = {"train_fraction": fraction, "samples": {"interaction": interaction}}
    OmegaConf.save(
        OmegaConf.create({"model": model_cfg, "data": data, "seed": seed}),
        run_dir / ".hydra" / "config.yaml",
    )
    (run_dir / "test_metrics.json").write_text(json.dumps(metrics))


def metrics(ade: float, ate: float = 1.0, cte: float = 0.5, curvature: float = 0.0) -> dict:
    values = {
        "test/ade": ade,
        "test/ate": ate,
        "test/cte": cte,
        "test/min_ade": ade / 2,
        "test/viol_curvature": curvature,
        "gt/viol_curvature": 0.0,
    }
    values |= {f"test/best_{e}_{s}s": s * 0.1 for e in ("ate", "cte") for s in (1, 2, 3)}
    for key in ("lateral_speed", "centripetal_accel", "traversal_accel_min", "traversal_accel_max"):
        values[f"test/viol_{key}"] = 0.0
        values[f"gt/viol_{key}"] = 0.0
    return values


def table_rows(report: str, title: str) -> dict[str, list[str]]:
    """The rows of the markdown table under ``title``, keyed by their first cell."""
    section = report.split(title, 1)[1].split("\n## ", 1)[0]
    lines = [line for line in section.splitlines() if line.startswith("|")]
    header, rows = lines[0], lines[2:]
    assert set(lines[1]) <= set("|-")
    return {
        cells[0]: cells[1:]
        for cells in ([c.strip() for c in row.strip("|").split("|")] for row in rows)
    } | {"header": [c.strip() for c in header.strip("|").split("|")]}


def test_aggregation_gives_means_and_sample_stds_and_tables_parse(tmp_path):
    fake_run(tmp_path, "a", "ptnet", 1, 1.0, 0, metrics(2.0, curvature=0.0))
    fake_run(tmp_path, "b", "ptnet", 1, 1.0, 1, metrics(4.0, curvature=0.0))
    fake_run(tmp_path, "c", "goalnet", 1, 1.0, 0, metrics(3.0, curvature=0.5))
    fake_run(tmp_path, "d", "goalnet", 1, 1.0, 1, metrics(3.0, curvature=0.7))
    fake_run(tmp_path, "e", "mtp", None, 1.0, 0, metrics(5.0))
    report = write_report(tmp_path).path.read_text()
    table1 = table_rows(report, "## Table 1")
    std = np.std([2, 4], ddof=1)
    assert table1["ptnet-1T"][:4] == ["2", "1.000 ± 0.000", "0.500 ± 0.000", f"3.000 ± {std:.3f}"]
    assert table1["goalnet-1T"][3] == "3.000 ± 0.000"
    assert table1["mtp"][3] == "5.000" and table1["mtp"][4:7] == ["2.44", "0.77", "2.77"]
    table2 = table_rows(report, "## Table 2")
    assert table2["goalnet-1T"][0] == f"60.000 ± {np.std([50, 70], ddof=1):.3f}"
    assert table2["ptnet-1T"][0] == "0.000 ± 0.000"
    assert "ground truth" in table2
    assert (tmp_path / "report" / "horizon.png").exists()
    csv_lines = (tmp_path / "report" / "runs.csv").read_text().splitlines()
    assert len(csv_lines) == 6


def test_sample_efficiency_states_the_matching_fraction(tmp_path):
    for fraction, ours, theirs in ((0.25, 4.0, 6.0), (0.5, 2.0, 3.0), (1.0, 1.0, 2.0)):
        fake_run(tmp_path, f"p{fraction}", "ptnet", 1, fraction, 0, metrics(2 * ours))
        fake_run(tmp_path, f"g{fraction}", "goalnet", 1, fraction, 0, metrics(2 * theirs))
    report = write_report(tmp_path).path.read_text()
    # goalnet's full-data best ADE is 2.0, which ptnet reaches at 50 %
    assert "at 50 % of the training logs" in report
    assert (tmp_path / "report" / "sample_efficiency.png").exists()


def test_matching_fraction_interpolates_linearly():
    fractions = np.array([0.1, 0.25, 0.5, 1.0])
    errors = np.array([3.0, 2.0, 1.5, 1.2])
    assert matching_fraction(fractions, errors, 1.75) == pytest.approx(0.375)
    assert matching_fraction(fractions, errors, 3.5) == pytest.approx(0.1)
    assert matching_fraction(fractions, errors, 1.0) is None


def test_collect_runs_reads_the_run_config(tmp_path):
    fake_run(tmp_path, "x", "goalnet", 3, 0.25, 2, metrics(1.0))
    (record,) = collect_runs(tmp_path)
    assert (record.variant, record.train_fraction, record.seed) == ("goalnet-3T", 0.25, 2)


def test_a_finished_run_is_skipped(make_config):
    cfg = make_config("model=cv", "skip_finished=true", "data.batch_size=-5")
    out = Path(cfg.paths.output_dir)
    out.mkdir(parents=True)
    (out / "test_metrics.json").write_text(json.dumps({"test/ade": 1.25}))
    # a bad batch size would stop any real run: the skip happens before anything is built
    assert train(cfg) == {"test/ade": 1.25}


def test_every_sweep_config_and_its_quick_variant_compose_with_their_parameters(make_config):
    for sweep in SWEEPS:
        for quick in (False, True):
            cfg = make_config(*sweep_overrides(sweep, quick), tiny=False)
            name = sweep_name(sweep, quick)
            assert cfg.sweep_name == name and cfg.skip_finished
            assert cfg.logger.wandb.group == name


def test_the_quick_variant_runs_the_quick_town_with_the_sweeps_quick_seeds_apart():
    from hydra import compose, initialize_config_dir

    from tests.conftest import CONF_DIR

    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(
            config_name="train",
            overrides=sweep_overrides("sample_efficiency", quick=True),
            return_hydra_config=True,
        )
    assert cfg.trainer.max_epochs == 8 and cfg.data.source.config.num_logs == 16
    assert cfg.hydra.sweeper.params.seed == cfg.sweep_quick_seeds == "0,1"
    assert cfg.hydra.sweeper.params["data.train_fraction"] == "0.1,0.25,0.5,1.0"
    assert cfg.hydra.sweep.dir.endswith("multirun/sample_efficiency_quick")


def test_sweep_runs_train_py_with_the_sweeps_overrides_then_the_command_lines(
    tmp_path, monkeypatch
):
    monkeypatch.setenv("PTNET_ROOT", str(tmp_path))
    commands = []

    def run(command, cwd):
        commands.append(command)
        return subprocess.CompletedProcess(command, 0)

    monkeypatch.setattr(subprocess, "run", run)
    assert sweep_main(["baselines", "--quick", "seed=0"]) == 1  # no finished run: no report
    assert commands[0][1:3] == ["-m", "ptnet.tasks.train"]
    assert commands[0][3:] == [
        "sweep=baselines",
        "+sweep/variant=quick",
        "sweep_name=baselines_quick",
        "seed=0",
    ]


def test_the_slurm_launcher_composes_with_a_sweep():
    from hydra import compose, initialize_config_dir

    from tests.conftest import CONF_DIR

    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        cfg = compose(
            config_name="train",
            overrides=[
                "sweep=sample_efficiency",
                "hydra/launcher=slurm",
                "hydra.launcher.partition=gpu",
            ],
            return_hydra_config=True,
        )
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("submitit_launcher.SlurmLauncher")
    assert launcher.partition == "gpu" and launcher.timeout_min == 240
    assert launcher.submitit_folder.endswith("multirun/sample_efficiency/.submitit/%j")
    assert cfg.hydra.sweeper.params["data.train_fraction"] == "0.1,0.25,0.5,1.0"


def test_the_report_and_runs_csv_name_the_metric_suite_and_warn_when_runs_mix_them(tmp_path):
    fake_run(tmp_path, "a", "ptnet", 1, 1.0, 0, {"metric_suite": "av2"} | metrics(2.0))
    fake_run(tmp_path, "b", "goalnet", 1, 1.0, 0, {"metric_suite": "av2"} | metrics(3.0))
    report = write_report(tmp_path).path.read_text()
    assert "follow the **av2** suite's rules" in report and "mix" not in report
    header = (tmp_path / "report" / "runs.csv").read_text().splitlines()[0].split(",")
    assert header[6] == "metric_suite" and "metric_suite" not in header[7:]

    fake_run(tmp_path, "c", "mtp", None, 1.0, 0, {"metric_suite": "nuscenes"} | metrics(4.0))
    fake_run(tmp_path, "d", "cv", None, 1.0, 0, metrics(5.0))  # written before suites existed
    report = write_report(tmp_path).path.read_text()
    assert (
        "**The runs mix metric suites: av2 (2 runs), nuscenes (1 runs), unrecorded (1 runs).**"
        in report
    )
    assert [r.metric_suite for r in collect_runs(tmp_path)] == [
        "av2",
        "av2",
        "nuscenes",
        "unrecorded",
    ]


def test_the_report_has_diagnostics_and_a_horizon_table_with_the_cte_crossover(tmp_path):
    def run_metrics(ate_scale: float, cte_by_second: dict[int, float], accuracy: float) -> dict:
        values = metrics(2.0)
        values |= {f"test/best_ate_{s}s": s * ate_scale for s in (1, 2, 3)}
        values |= {f"test/best_cte_{s}s": cte for s, cte in cte_by_second.items()}
        return values | {"test/goal_accuracy": accuracy, "test/jerk": 1.5, "gt/jerk": 1.0}

    fake_run(tmp_path, "a", "ptnet", 1, 1.0, 0, run_metrics(0.1, {1: 0.3, 2: 0.2, 3: 0.1}, 0.8))
    fake_run(tmp_path, "b", "goalnet", 1, 1.0, 0, run_metrics(0.2, {1: 0.1, 2: 0.3, 3: 0.2}, 0.6))
    fake_run(tmp_path, "c", "mtp", None, 1.0, 0, metrics(3.0))
    report = write_report(tmp_path).path.read_text()
    diagnostics = table_rows(report, "## Diagnostics")
    header = diagnostics["header"]
    assert diagnostics["ptnet-1T"][header.index("Goal accuracy") - 1] == "0.800"
    assert diagnostics["mtp"][header.index("Goal accuracy") - 1] == "n/a"
    assert diagnostics["ptnet-1T"][header.index("Jerk [m/s³]") - 1] == "1.500"
    horizon = table_rows(report, "## Error versus horizon")
    assert horizon["ATE ptnet-1T"] == ["0.100", "0.200", "0.300"]
    assert horizon["CTE goalnet-1T"] == ["0.100", "0.300", "0.200"]
    assert "at most goalnet-1T's at every horizon second" in report
    assert "CTE is below goalnet-1T's from 2 s on" in report


def test_sweep_logs_the_reports_tables_and_figures_to_the_sweeps_wandb_group(tmp_path, monkeypatch):
    monkeypatch.setenv("PTNET_ROOT", str(tmp_path))
    monkeypatch.setenv("WANDB_MODE", "offline")
    sweep_dir = tmp_path / "multirun" / "baselines_quick"
    fake_run(sweep_dir, "a", "ptnet", 1, 1.0, 0, metrics(2.0))
    fake_run(sweep_dir, "b", "goalnet", 1, 1.0, 0, metrics(3.0))
    for name in ("a", "b"):  # the runs' logger config, as conf/sweep gives it
        config_path = sweep_dir / name / ".hydra" / "config.yaml"
        config = OmegaConf.load(config_path)
        config.sweep_name = "baselines_quick"
        config.logger = {"wandb": {"project": "ptnet", "group": "${sweep_name}"}}
        OmegaConf.save(config, config_path)
    assert sweep_main(["baselines", "--quick", "--report-only"]) == 0
    report_dir = sweep_dir / "report"
    assert (report_dir / "report.md").exists()
    run_id = (report_dir / "wandb_id.txt").read_text().strip()
    (run,) = (report_dir / "wandb").glob(f"offline-run-*-{run_id}")
    media = run / "files" / "media"
    tables = sorted(p.name.split("_")[0] for p in (media / "table" / "tables").glob("*.json"))
    assert tables == ["diagnostics", "horizon", "table1", "table2"]
    assert [p.name.split("_")[0] for p in (media / "images" / "figures").glob("*.png")] == [
        "horizon"
    ]
    assert wandb_destination(sweep_dir) == ("ptnet", "baselines_quick")


def test_the_interaction_table_pairs_the_runs_by_seed_and_states_the_gain(tmp_path):
    runs = [(2.0, 1.5, 1.25), (3.0, 2.0, 2.0)]
    for seed, (without, with_features, capped) in enumerate(runs):
        fake_run(tmp_path, f"p{seed}", "ptnet", 1, 1.0, seed, metrics(without))
        fake_run(tmp_path, f"q{seed}", "ptnet", 1, 1.0, seed, metrics(with_features), True)
        fake_run(tmp_path, f"r{seed}", "ptnet", 1, 1.0, seed, metrics(capped), True, True)
    report = write_report(tmp_path)
    text = report.path.read_text()
    rows = table_rows(text, "## Interaction features")
    assert rows["ptnet-1T"][0] == "2" and rows["ptnet-1T+interaction"][0] == "2"
    assert rows["ptnet-1T+interaction"][3] == f"1.750 ± {np.std([1.5, 2.0], ddof=1):.3f}"
    capped_ade = f"1.625 ± {np.std([1.25, 2.0], ddof=1):.3f}"
    assert rows["ptnet-1T+interaction+leader_cap"][3] == capped_ade
    gain = f"ADE {0.75:.3f} ± {np.std([0.5, 1.0], ddof=1):.3f} m"
    assert "ptnet-1T+interaction, gain of the features over 2 seeds" in text and gain in text
    cap_gain = f"ADE {0.125:.3f} ± {np.std([0.25, 0.0], ddof=1):.3f} m"
    assert "ptnet-1T+interaction+leader_cap, gain of the cap over 2 seeds" in text
    assert cap_gain in text and "interaction" in report.tables
    plain = tmp_path / "plain"
    fake_run(plain, "a", "ptnet", 1, 1.0, 0, metrics(2.0))
    assert "Interaction features" not in write_report(plain).path.read_text()


def test_the_report_tables_the_speed_bands_of_runs_that_wrote_them(tmp_path):
    def banded(ade_slow: float, ade_fast: float) -> dict:
        values = metrics(2.0)
        bands = (("0-3", ade_slow, 10.0), ("3-6", ade_fast, 30.0), ("6-inf", 0.0, 0.0))
        for band, ade, actors in bands:
            values |= {
                f"test/by_speed/{band}/actors": actors,
                f"test/by_speed/{band}/ade": ade,
                f"test/by_speed/{band}/oracle_goal_ade": ade / 2,
            }
        return values

    fake_run(tmp_path, "a", "ptnet", 1, 1.0, 0, banded(1.0, 3.0))
    fake_run(tmp_path, "b", "ptnet", 1, 1.0, 1, banded(2.0, 5.0))
    fake_run(tmp_path, "c", "mtp", None, 1.0, 0, metrics(3.0))
    report = write_report(tmp_path)
    rows = report.tables["by_speed"].rows
    assert rows[:2] == [
        ["ptnet-1T", "0-3", "10", f"1.500 ± {np.std([1, 2], ddof=1):.3f}", "n/a"]
        + [f"0.750 ± {np.std([0.5, 1], ddof=1):.3f}", "n/a"],
        ["ptnet-1T", "3-6", "30", f"4.000 ± {np.std([3, 5], ddof=1):.3f}", "n/a"]
        + [f"2.000 ± {np.std([1.5, 2.5], ddof=1):.3f}", "n/a"],
    ]
    assert len(rows) == 2  # no row for the empty band, none for mtp, whose run wrote no bands
    assert "## By current speed" in report.path.read_text()
    fake_free = tmp_path / "without"
    fake_run(fake_free, "a", "ptnet", 1, 1.0, 0, metrics(2.0))
    assert "by_speed" not in write_report(fake_free).tables
