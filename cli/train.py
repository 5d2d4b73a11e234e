"""Train the waypoint network on `deepway synth` fields and export ONNX (needs PyTorch: the train extra)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from .common import Overwrite, Verbose, run


def train(
    data_dirs: Annotated[list[Path], typer.Argument(help="Dataset folders made by `deepway synth`.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="ONNX model to write.")] = Path("models/deepway.onnx"),
    epochs: Annotated[int, typer.Option(help="Epochs on random crops (paper: 200).")] = 200,
    full_epochs: Annotated[int, typer.Option(help="Final epochs on whole fields.")] = 0,
    crop: Annotated[int, typer.Option(help="Crop side in px, a multiple of 16 (0: whole fields).")] = 384,
    batch: Annotated[int, typer.Option(help="Batch size (paper: 16).")] = 16,
    lr: Annotated[float, typer.Option(help="Adam learning rate (paper: 3e-4).")] = 3e-4,
    cosine: Annotated[bool, typer.Option(help="Cosine decay of the learning rate to lr/20.")] = False,
    samples_per_epoch: Annotated[int, typer.Option(help="Crops per epoch (0: one per field).")] = 0,
    placement: Annotated[str, typer.Option(help="Waypoint placement of the data: paper|followup.")] = "followup",
    seed: Annotated[int, typer.Option(help="Seed of the split and the sampling.")] = 0,
    threads: Annotated[int, typer.Option(help="CPU threads.")] = 2,
    run_name: Annotated[str, typer.Option("--run", help="Checkpoint folder name under ~/.cache/deepway.")] = "default",
    resume: Annotated[bool, typer.Option("--resume", help="Continue from the run's last checkpoint.")] = False,
    init: Annotated[str | None, typer.Option("--init", help="Start from an ONNX model (a .onnx path: fine-tuned with its normalisation frozen) or the best weights of an earlier "
                                             "run (fine-tuning on new data).")] = None,
    export_only: Annotated[bool, typer.Option("--export-only", help="Only export the run's best checkpoint "
                                              "so far to --out (the run may still be going).")] = False,
    overwrite: Overwrite = False,
    verbose: Verbose = False,
) -> None:
    def body():
        try:
            import torch  # noqa: F401
        except ImportError:
            from deepway_gis.errors import InputError

            raise InputError("training needs PyTorch: pip install 'deepway[train]' (torch==2.13.0)") from None
        from deepway_gis.errors import InputError
        from deepway_gis.learn.train import TrainSettings, export_run
        from deepway_gis.learn.train import train as run_training

        _check_train(data_dirs, out, epochs, full_epochs, crop, batch, lr, samples_per_epoch, threads, run_name,
                     resume, init, export_only, overwrite)
        if export_only:
            meta = export_run(run_name, out)
            typer.echo(f"wrote {out}: validation AP {meta['deepway.val_ap']} (epoch {meta['deepway.epoch']})")
            return

        if crop % 16:
            raise InputError(f"--crop must be a multiple of 16, got {crop}")
        if placement not in ("paper", "followup"):
            raise InputError(f"--placement must be paper or followup, got {placement}")
        settings = TrainSettings(
            data_dirs=[str(Path(d).resolve()) for d in data_dirs], out=str(out), epochs=epochs, full_epochs=full_epochs,
            crop=crop, batch=batch, lr=lr, cosine=cosine, samples_per_epoch=samples_per_epoch,
            placement=placement, seed=seed, threads=threads, run=run_name, init=init,
        )
        meta = run_training(settings, resume=resume, progress=_progress())
        typer.echo(f"wrote {out}: validation AP {meta['deepway.val_ap']} (epoch {meta['deepway.epoch']})")

    run(body, verbose)


def _check_train(data_dirs, out: Path, epochs: int, full_epochs: int, crop: int, batch: int, lr: float,
                 samples_per_epoch: int, threads: int, run_name: str, resume: bool, init: str | None,
                 export_only: bool, overwrite: bool) -> None:
    """Every option and the output, before any work (a QA review: ``--out`` replaced the shipped
    model, or a dataset's waypoints.csv, without a word, and a missing folder failed only after
    the whole run; --batch 0, --lr nan, --threads 0, a missing --init were tracebacks)."""
    import math

    from deepway_gis.atomic import check_writable
    from deepway_gis.errors import InputError
    from deepway_gis.learn.train import CACHE, _is_onnx

    for name, value, low in (("--epochs", epochs, 0 if export_only else 1), ("--full-epochs", full_epochs, 0),
                             ("--crop", crop, 0), ("--batch", batch, 1), ("--samples-per-epoch", samples_per_epoch, 0),
                             ("--threads", threads, 1)):
        if value < low:
            raise InputError(f"{name} must be at least {low}, got {value}")
    if not (math.isfinite(lr) and lr > 0):
        raise InputError(f"--lr must be a positive number, got {lr}")
    if not run_name or Path(run_name).name != run_name or run_name in (".", ".."):
        raise InputError(f"--run must be a plain name (a folder under {CACHE}), got {run_name!r}")
    if out.suffix.lower() != ".onnx":
        raise InputError(f"--out must name an .onnx file, got {out}")
    check_writable([out], overwrite)
    target = out.resolve()
    for d in data_dirs:
        if Path(d).resolve() in target.parents:
            raise InputError(f"--out {out} lies in the training data folder {d}; name a file outside it")
    if init and _is_onnx(init):
        if not Path(init).is_file():
            raise InputError(f"--init {init}: no such model file")
        if Path(init).resolve() == target:
            raise InputError(f"--out {out} is the --init model; name another file")
    elif init and not (CACHE / init / "best.pt").is_file():
        raise InputError(f"--init {init}: neither an .onnx file nor a run with a best checkpoint in {CACHE}")
    if not export_only and not resume and (CACHE / run_name / "last.pt").is_file() and not overwrite:
        raise InputError(f"run {run_name!r} has checkpoints in {CACHE / run_name}: --resume to continue it, another "
                         "--run to start a new one, or --overwrite to start it again")


def _progress():
    """A rich progress bar on a terminal; one log line per 50 steps and per epoch otherwise."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    interactive = sys.stderr.isatty()
    bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                   TextColumn("{task.fields[info]}"), TimeRemainingColumn(), transient=False) if interactive else None
    task = {"id": None, "epoch": None}

    def update(ev: dict) -> None:
        if "epoch_done" in ev:
            r = ev["epoch_done"]
            msg = f"epoch {r['epoch']}: loss {r['loss']:.3f} val AP@8 {r['ap8']:.4f} AP@4 {r['ap4']:.4f} AP@2 {r['ap2']:.4f} ({r['seconds']} s)"
            (bar.console.print if bar else lambda m: print(m, file=sys.stderr, flush=True))(msg)
            return
        if bar:
            if task["epoch"] != ev["epoch"]:
                if task["id"] is None:
                    bar.start()
                else:
                    bar.remove_task(task["id"])
                task["id"] = bar.add_task(f"epoch {ev['epoch']}/{ev['epochs']}", total=ev["steps"], info="")
                task["epoch"] = ev["epoch"]
            bar.update(task["id"], completed=ev["step"], info=f"loss {ev['loss']:.3f}")
        elif ev["step"] % 50 == 0:
            print(f"epoch {ev['epoch']}/{ev['epochs']} step {ev['step']}/{ev['steps']} loss {ev['loss']:.4f}",
                  file=sys.stderr, flush=True)

    return update
