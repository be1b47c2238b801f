"""Benchmarks with ratios, run by ``python -m ptnet.tasks.bench [figures=[...]] [repeats=N]
[av2=PATH] [scale_root=DIR]`` (``conf/bench.yaml``).

Every figure is the median over ``repeats`` timed runs (after warm-up runs), printed next to its
reference measured in the same process, as a ratio; a figure and its reference run in turns
(:func:`paired_median_seconds`), so a slower stretch of a shared machine slows both; the
targets are the issue's. What is timed:

1. decoder: everything after the encoder (``net.decode``), forward + backward, on the same
   embeddings: PTNet's temporal-profile head and Pure Pursuit rollout vs GoalNet's path-frame
   head and path-to-Cartesian conversion (64 actors x 6 goals x 3 temporal modes, 6 s at
   10 Hz), every goal rolled out and, *as trained*, only the goals the loss scores (those the
   future matches, half of them here as in the default town's training batches);
2. training step: a whole PTNet step (forward, loss, backward, optimizer) vs GoalNet's, same
   batch, same encoder;
3. inference: the 64 actors of one scene, no grad, PTNet vs GoalNet; then inference and a
   training step on the first test batch of the default town (its goal counts, padded goal
   slots as the loops see them; PTNet rolls out only the real goals), 1T and the default layout;
4. data: time to draw a training batch from the DataModule vs a PTNet training step; the
   synthetic town's generation rate;
5. preprocessing: one AV2 scenario through our converter and sample builder vs the bare ``av2``
   load of its parquet and map, then our time per stage (skipped without the AV2 samples or
   the ``av2`` package);
6. the trainer: iterations per second of the real Lightning ``Trainer`` loop on the default
   config (``python train.py``'s data, model and batch size), PTNet vs GoalNet, with the
   training time of the default job that follows, and the slowdown of a PTNet run next to a
   process that keeps one core busy;
7. the fused kernels' first call in a fresh process: compiled with an empty numba cache, then
   loaded from it by a second process;
8. the sample cache: trainer iterations per second with the memory-mapped cache vs the same
   cache read into RAM (default config, PTNet), its bytes per sample on disk, and the cost
   of its verification: the cheap check of every load and the full checksum pass, each
   against the mapped load and the load into RAM;
9. with ``scale_root=DIR`` (an AV2-format dataset, e.g. the exported town): preprocessing
   per scenario, our converter and sample builder vs av2's bare load of the same files, and
   scenarios per second per core, and our time per stage;
10. the scene encoder: its forward + backward against the goal graph's, PTNet's training step
    with each, and the propose-and-refine net's step (at each of ``figure_threads``);
and how the decoder scales with the horizon (3/6/12 s) and the temporal modes (1/3/6), and what
its layers beyond the paper cost (figure 1 without the map-free path, then without the lateral
offsets as well). The data figures (4, 5, 8 and 9) are timed by :mod:`ptnet.tools.bench_data`.
Figures 1-3 are measured at each of ``figure_threads`` (torch's and numba's intra-op threads).
Memory: bytes autograd saves for backward in one training step of each model, and (on Linux)
the peak resident memory of training steps above the memory before them, each model in a fresh
process.
"""

from __future__ import annotations

import copy
import json
import multiprocessing as mp
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import lightning as L
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.utils import instantiate

from ptnet.data.batch import GOAL_FIELDS, Batch
from ptnet.data.samples.builder import build_samples
from ptnet.data.samples.config import SampleConfig
from ptnet.data.samples.scene import SceneConfig
from ptnet.data.sources.synthetic.config import SyntheticTownConfig
from ptnet.data.sources.synthetic.generate import generate_scenarios
from ptnet.losses.goal_modes import GoalModeLoss
from ptnet.models.nets.ptnet import PTNet
from ptnet.runtime import config_dir, set_threads
from ptnet.tools.bench_report import report

ACTORS, GOALS, MODES = 64, 6, 3


def median_seconds(fn: Callable[[], object], repeats: int, warmup: int = 2) -> float:
    """Median wall time of ``fn()`` over ``repeats`` runs after ``warmup`` runs (seconds)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def paired_median_seconds(
    fn: Callable[[], object], reference: Callable[[], object], repeats: int, warmup: int = 2
) -> tuple[float, float]:
    """Median wall times (seconds) of ``fn()`` and ``reference()`` over ``repeats`` runs each,
    after ``warmup`` runs each, the two timed in turns."""
    for _ in range(warmup):
        fn()
        reference()
    times: tuple[list[float], list[float]] = ([], [])
    for _ in range(repeats):
        for timed, call in zip(times, (fn, reference), strict=True):
            start = time.perf_counter()
            call()
            timed.append(time.perf_counter() - start)
    return statistics.median(times[0]), statistics.median(times[1])


def bench_config(*overrides: str):
    """The training config with ``overrides`` (no outputs are written), composed inside the
    running Hydra application (``python -m ptnet.tasks.bench``) or on its own."""
    if GlobalHydra.instance().is_initialized():
        return compose(config_name="train", overrides=list(overrides))
    with initialize_config_dir(config_dir=str(config_dir()), version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides))


def scene_batch(future_steps: int = 60, scene: bool = False) -> Batch:
    """64 actors with 6 goal paths each from a small synthetic town (goals cycled to fill 6);
    with ``scene``, their scene context too (``data.samples.scene``'s defaults)."""
    config = SyntheticTownConfig(
        num_logs=4,
        log_duration=4.0 + 0.1 * future_steps,
        vehicles_per_log=24,
        towns=2,
        future_steps=future_steps,
    )
    samples = build_samples(
        generate_scenarios(config, 0),
        SampleConfig(scene=SceneConfig(enabled=scene)),
        20,
        future_steps,
        0.1,
    )
    batch = Batch.from_tensors(samples.tensors, slice(0, ACTORS))
    counts = batch.goal_mask.sum(-1)
    cycle = torch.arange(GOALS)[None] % counts[:, None]  # [B, 6] goal slots to copy
    fields = {}
    for name in GOAL_FIELDS:
        values = getattr(batch, name)
        index = cycle.reshape(ACTORS, GOALS, *[1] * (values.ndim - 2)).expand(
            ACTORS, GOALS, *values.shape[2:]
        )
        fields[name] = values.gather(1, index)
    fields["goal_mask"] = torch.ones(ACTORS, GOALS, dtype=torch.bool)
    return replace(batch, **fields)


def modules(temporal_modes: int = 1, future_steps: int = 60, fill_modes: int | None = None) -> dict:
    """PTNet and GoalNet LightningModules with the same encoder weights: ``temporal_modes``
    per goal and, with ``fill_modes``, reserve profiles up to it (None: the paper's layout, so
    that a row's modes are the ones it names)."""
    nets = {}
    for model in ("ptnet", "goalnet"):
        cfg = bench_config(
            f"model={model}",
            f"model.temporal_modes={temporal_modes}",
            f"model.fill_modes={'null' if fill_modes is None else fill_modes}",
            f"data.future_steps={future_steps}",
        )
        torch.manual_seed(0)
        nets[model] = instantiate(cfg.model.module)
    nets["goalnet"].net.encoder.load_state_dict(nets["ptnet"].net.encoder.state_dict())
    return nets


def after_encoder(net, batch: Batch, embeddings, as_trained: bool = False) -> Callable[[], None]:
    """Forward + backward of ``net.decode`` (all after the encoder) on fixed embeddings; with
    ``as_trained``, PTNet rolls out only the goals its loss scores, as in its training step
    (:meth:`~ptnet.models.nets.ptnet.PTNet.decode`; other nets decode every goal)."""
    goals_rolled = {}
    if as_trained and isinstance(net, PTNet):
        goals_rolled = {"rollout_goals": GoalModeLoss.scored_goals(batch)}

    def run() -> None:
        actor, edges, goals = (e.detach().requires_grad_() for e in embeddings)
        prediction = net.decode(batch, actor, edges, goals, **goals_rolled)
        real = prediction.mode_mask
        total = prediction.trajectories[real].sum() + prediction.headings[real].sum()
        (total + prediction.log_probs[real].sum()).backward()

    return run


def training_step(module, batch: Batch) -> Callable[[], None]:
    """One training step as training takes it: the loss, its backward and the configured
    optimizer's step (``model.module.optimizer``)."""
    optimizer = module.hparams.optimizer(params=module.net.parameters())

    def run() -> None:
        optimizer.zero_grad()
        _, losses = module.model_step(batch)
        losses["loss"].backward()
        optimizer.step()

    return run


def inference(module, batch: Batch) -> Callable[[], None]:
    def run() -> None:
        with torch.no_grad():
            module.net(batch)

    return run


def saved_bytes(module, batch: Batch) -> int:
    """Bytes of the distinct tensors autograd saves for backward in one training step."""
    storages: dict[int, int] = {}

    def pack(tensor: torch.Tensor) -> torch.Tensor:
        storage = tensor.untyped_storage()
        storages[storage.data_ptr()] = storage.nbytes()
        return tensor

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda tensor: tensor):
        _, losses = module.model_step(batch)
    losses["loss"].backward()
    return sum(storages.values())


def _status_kib(field: str) -> int:
    """A ``/proc/self/status`` memory field (``VmRSS``, ``VmHWM``) in KiB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise KeyError(field)


def _step_peak_rss(model: str) -> float:
    """In a fresh process: peak resident memory during 3 training steps of ``model`` (1T) on
    the scene batch, above the resident memory before them (MiB). Linux: the peak is reset
    through ``/proc/self/clear_refs`` after the batch and module are built and one warm-up
    step has run."""
    torch.set_num_threads(1)
    batch = scene_batch()
    module = modules(temporal_modes=1)[model]
    step = training_step(module, batch)
    step()
    Path("/proc/self/clear_refs").write_text("5")
    before = _status_kib("VmRSS")
    for _ in range(3):
        step()
    return (_status_kib("VmHWM") - before) / 1024


def step_peak_memory(model: str) -> float:
    """:func:`_step_peak_rss` of ``model`` measured in a spawned process (MiB)."""
    with mp.get_context("spawn").Pool(1) as pool:
        return pool.apply(_step_peak_rss, (model,))


def decoder_breakdown(nets: dict, batch: Batch, embeddings, repeats: int) -> None:
    """Figure 1's PTNet decoder without its layers beyond the paper, each line vs GoalNet's head:
    without the map-free path, then without the lateral offsets as well (the paper's decoder),
    so that the differences to figure 1 show what each layer costs."""
    net = copy.deepcopy(nets["ptnet"].net)
    layers = (("map_free_path", "no map-free path"), ("lateral_offset", "the paper's layers"))
    for layer, name in layers:
        setattr(net, layer, None)
        report(
            f"   decoder, {name}: PTNet vs GoalNet",
            *paired_median_seconds(
                after_encoder(net, batch, embeddings),
                after_encoder(nets["goalnet"].net, batch, embeddings),
                repeats,
            ),
            None,
        )


def bench_scene(repeats: int) -> None:
    """Figure 10: the scene encoder against the goal graph on the same 64 actors (their scene
    context built): encoder forward + backward, PTNet's training step with each (the cost of
    an epoch), and the propose-and-refine net's step against PTNet-graph's."""
    batch = scene_batch(scene=True)
    steps = {}
    for name, overrides in (
        ("graph", ("model=ptnet", "data.samples.scene.enabled=true")),
        ("scene", ("model=ptnet", "model/encoder=scene")),
        ("propose_refine", ("model=propose_refine",)),
    ):
        torch.manual_seed(0)
        steps[name] = instantiate(bench_config(*overrides).model.module)

    def encoder_step(module) -> Callable[[], None]:
        def run() -> None:
            actor, edges, goals = module.net.encoder(batch)
            (actor.sum() + edges.sum() + goals.sum()).backward()

        return run

    report(
        "10. scene encoder fwd+bwd (64 actors) vs the goal graph's",
        *paired_median_seconds(encoder_step(steps["scene"]), encoder_step(steps["graph"]), repeats),
        None,
    )
    graph_step = training_step(steps["graph"], batch)
    report(
        "    PTNet training step, scene vs graph encoder (an epoch's cost)",
        *paired_median_seconds(training_step(steps["scene"], batch), graph_step, repeats),
        3.0,
    )
    report(
        "    propose_refine training step vs PTNet-graph's",
        *paired_median_seconds(training_step(steps["propose_refine"], batch), graph_step, repeats),
        None,
    )


def town_test_batch(cache_dir: Path | None) -> Batch:
    """The first test batch of the default config (256 actors of the default town, their goal
    slots padded as the trainer and the test loop see them)."""
    return next(iter(default_datamodule(cache_dir).test_dataloader()))


def decoder_rows(
    name: str,
    nets: dict,
    batch: Batch,
    embeddings,
    repeats: int,
    target: float | None,
    as_trained_too: bool = True,
) -> None:
    """Figure 1's line ``name``: ``nets``' PTNet decoder, every goal rolled out, against
    GoalNet's, then (``as_trained_too``) PTNet's as trained, which has the ``target``: a
    forward + backward is a training step's, which rolls out the goals the loss scores
    (inference, every goal rolled out, has figure 3's target)."""
    for as_trained in (False, True) if as_trained_too else (False,):
        report(
            f"{name}{', as trained' if as_trained else ', every goal'}: PTNet vs GoalNet",
            *paired_median_seconds(
                after_encoder(nets["ptnet"].net, batch, embeddings, as_trained),
                after_encoder(nets["goalnet"].net, batch, embeddings),
                repeats,
            ),
            target if as_trained else None,
        )


def bench_models(repeats: int, memory: bool, town_batch: Batch | None = None) -> None:
    """Figures 1-3 (and, with ``town_batch``, inference on it) at the current threads."""
    batch = scene_batch()
    nets = modules(temporal_modes=MODES)
    embeddings = nets["ptnet"].net.encoder(batch)
    decoder_rows("1. decoder fwd+bwd (64x6x3, 6 s)", nets, batch, embeddings, repeats, 1.0)
    decoder_breakdown(nets, batch, embeddings, repeats)
    for horizon in (3, 6, 12):
        steps = 10 * horizon
        scaled = scene_batch(steps) if steps != 60 else batch
        scaled_nets = modules(temporal_modes=MODES, future_steps=steps)
        decoder_rows(
            f"   decoder at {horizon:2d} s horizon, 3 modes",
            scaled_nets,
            scaled,
            scaled_nets["ptnet"].net.encoder(scaled),
            repeats,
            1.2 if horizon == 12 else None,
            as_trained_too=horizon == 12,
        )
    for modes in (1, 3, 6):
        decoder_rows(
            f"   decoder with {modes} temporal modes, 6 s",
            modules(temporal_modes=modes),
            batch,
            embeddings,
            repeats,
            1.2 if modes == 6 else None,
            as_trained_too=modes == 6,
        )
    nets = modules(temporal_modes=1)
    report(
        "2. training step (64 actors, 1T): PTNet vs GoalNet",
        *paired_median_seconds(
            training_step(nets["ptnet"], batch), training_step(nets["goalnet"], batch), repeats
        ),
        1.0,
    )
    filled = modules(temporal_modes=1, fill_modes=6)
    report(
        "   training step, 1T + reserve profiles to K = 6 (the default): PTNet vs GoalNet",
        *paired_median_seconds(
            training_step(filled["ptnet"], batch), training_step(filled["goalnet"], batch), repeats
        ),
        None,
    )
    report(
        "3. scene inference (64 actors, 1T, no grad): PTNet vs GoalNet",
        *paired_median_seconds(
            inference(nets["ptnet"], batch), inference(nets["goalnet"], batch), repeats
        ),
        1.0,
    )
    if town_batch is not None:
        town_rows = (("inference", inference, 1.0), ("training step", training_step, None))
        for layout, town_nets in (("1T", nets), ("the default", filled)):
            for kind, run, goal in town_rows:
                report(
                    f"   {kind}, a default-town test batch ({len(town_batch)} actors, padded goal "
                    f"slots), {layout}: PTNet vs GoalNet",
                    *paired_median_seconds(
                        run(town_nets["ptnet"], town_batch),
                        run(town_nets["goalnet"], town_batch),
                        repeats,
                    ),
                    goal,
                )
    if memory:
        memory_figures(nets, batch)


def memory_figures(nets: dict, batch: Batch) -> None:
    """The bytes autograd saves in a training step of ``nets`` on ``batch`` and (Linux) the
    peak resident memory of a step, PTNet vs GoalNet."""
    ptnet_bytes, goalnet_bytes = (saved_bytes(nets[m], batch) for m in ("ptnet", "goalnet"))
    report(
        "   memory saved for backward per step: PTNet vs GoalNet",
        ptnet_bytes / 2**20,
        goalnet_bytes / 2**20,
        None,
        unit="MiB",
    )
    if Path("/proc/self/clear_refs").exists():
        report(
            "   peak memory of a training step (above resident): PTNet vs GoalNet",
            step_peak_memory("ptnet"),
            step_peak_memory("goalnet"),
            None,
            unit="MiB",
        )


class _BatchClock(L.Callback):
    """Wall time from the start of training batch ``skip`` to the end of the last batch."""

    def __init__(self, skip: int):
        self.skip = skip
        self.start = self.end = 0.0
        self.batches = 0

    def on_train_batch_start(self, trainer, module, batch, batch_idx) -> None:
        if batch_idx == self.skip:
            self.start = time.perf_counter()

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx) -> None:
        self.end = time.perf_counter()
        self.batches = batch_idx + 1 - self.skip


def default_datamodule(cache_dir: Path | None, in_memory: bool = False):
    """The default config's DataModule, set up (its sample cache built if missing), its
    samples memory-mapped or (``in_memory``) read into RAM."""
    overrides = [f"data.cache_dir={cache_dir}"] if cache_dir else []
    cfg = bench_config(*overrides, f"data.cache_in_memory={in_memory}")
    datamodule = instantiate(cfg.data)
    datamodule.setup()
    return datamodule


def trainer_seconds_per_batch(model: str, datamodule, batches: int) -> float:
    """Seconds per training batch of the real ``Trainer`` loop with the default config's
    ``model`` on ``datamodule`` (after 5 warm-up batches; no validation, logging or
    checkpoints)."""
    cfg = bench_config(f"model={model}")
    L.seed_everything(cfg.seed)
    clock = _BatchClock(skip=5)
    trainer = L.Trainer(
        accelerator="cpu",
        devices=1,
        max_epochs=1,
        limit_train_batches=batches + clock.skip,
        limit_val_batches=0,
        gradient_clip_val=cfg.trainer.gradient_clip_val,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        callbacks=[clock],
    )
    trainer.fit(instantiate(cfg.model.module), datamodule=datamodule)
    return (clock.end - clock.start) / clock.batches


def _keep_one_core_busy() -> None:
    while True:
        pass


def bench_trainer(batches: int, cache_dir: Path | None) -> None:
    cfg = bench_config()
    set_threads(cfg.threads)
    datamodule = default_datamodule(cache_dir)
    epoch_batches = len(datamodule.train_dataloader())
    ptnet = trainer_seconds_per_batch("ptnet", datamodule, batches)
    goalnet = trainer_seconds_per_batch("goalnet", datamodule, batches)
    report(
        f"6. trainer loop, default config, threads={cfg.threads}: PTNet vs GoalNet",
        ptnet,
        goalnet,
        1.3,
    )
    epochs = cfg.trainer.max_epochs
    print(
        f"   {1 / ptnet:.1f} vs {1 / goalnet:.1f} it/s; the default job's training: "
        f"{epochs} epochs x {epoch_batches} batches = {epochs * epoch_batches * ptnet:.0f} s "
        f"for PTNet, {epochs * epoch_batches * goalnet:.0f} s for GoalNet (without validation)",
        flush=True,
    )
    for threads in sorted({cfg.threads, 2}):
        set_threads(threads)
        idle = trainer_seconds_per_batch("ptnet", datamodule, batches)
        spinner = mp.get_context("spawn").Process(target=_keep_one_core_busy, daemon=True)
        spinner.start()
        try:
            busy = trainer_seconds_per_batch("ptnet", datamodule, batches)
        finally:
            spinner.terminate()
            spinner.join()
        report(
            f"   PTNet trainer next to one busy core vs idle, threads={threads}",
            busy,
            idle,
            2.5 if threads == cfg.threads else None,
        )
    set_threads(cfg.threads)


_FIRST_CALL = (
    "import json, time; start = time.perf_counter(); "
    "from ptnet.models.decoders import path_fused as p, pure_pursuit_fused as f; "
    "from ptnet.models.encoders import attention_fused as a; "
    "seconds = f.warm_up() + p.warm_up() + a.warm_up(); "
    "hits = f.kernels_loaded_from_cache(f.KERNELS + p.KERNELS + a.KERNELS); "
    "print(json.dumps([time.perf_counter() - start, seconds, hits]))"
)
FUSED_KERNELS = 8  # the rollout's two, the path layers' four, the scene attention's two


def first_calls_in_fresh_processes(cache_dir: Path, processes: int = 2) -> list[list]:
    """The fused kernels' first call in ``processes`` fresh processes, one after the other,
    sharing numba's cache folder ``cache_dir``: ``[seconds with the import, seconds of the
    calls, kernels loaded from the cache]`` for each."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir)}
    command = [sys.executable, "-c", _FIRST_CALL]
    runs = (
        subprocess.run(command, capture_output=True, text=True, env=env, check=True)
        for _ in range(processes)
    )
    return [json.loads(run.stdout) for run in runs]


def bench_jit() -> None:
    """First call of the fused kernels in two fresh processes sharing an empty numba cache."""
    with tempfile.TemporaryDirectory() as cache:
        (cold_total, cold, _), (warm_total, warm, hits) = first_calls_in_fresh_processes(
            Path(cache)
        )
    print(
        f"7. fused kernels, first call in a fresh process: {cold:.1f} s compiling (empty numba "
        f"cache; {cold_total:.1f} s with the import), {warm:.2f} s loading {hits} of "
        f"{FUSED_KERNELS} kernels from the cache ({warm_total:.1f} s with the import)",
        flush=True,
    )
