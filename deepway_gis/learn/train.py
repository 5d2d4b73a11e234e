"""Training of the DeepWay network on synthetic fields, and ONNX export (needs the [train] extra).

Budget on a 2-core CPU (measured, see README "Model card"): a forward + backward pass of a
384 x 384 crop costs about 0.25 s with bfloat16 autocast, so training uses random crops of the
800 x 800 fields (centred on a waypoint most of the time, so every batch sees row ends, and
anywhere otherwise, so it also sees crop edges that cut rows, which are not row ends), the eight
flips/rotations of the square, then optionally a few full-size epochs.

Checkpoints live outside the work tree (default ``~/.cache/deepway/<run>``) and are written
atomically every few minutes and at the end of each epoch; ``resume=True`` continues from the
latest one, including the optimiser and the random generator, so an interrupted run carries on.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError

CACHE = Path(os.environ.get("DEEPWAY_CACHE", Path.home() / ".cache" / "deepway"))


@dataclass
class TrainSettings:
    data_dirs: list[str]
    out: str
    epochs: int = 200  # paper: 200 epochs
    batch: int = 16  # paper: batch 16
    lr: float = 3e-4  # paper: Adam, fixed 3e-4
    cosine: bool = False  # cosine decay of the learning rate to lr / 20 (not in the paper)
    crop: int = 384  # random crop side in px (multiple of 16); 0 = full fields
    full_epochs: int = 0  # final epochs at full field size
    samples_per_epoch: int = 0  # 0: one crop per training field
    val_fraction: float = 0.05
    val_images: int = 100
    placement: str = "followup"
    seed: int = 0
    threads: int = 2
    run: str = "default"
    checkpoint_minutes: float = 5.0
    init: str | None = None  # start from the best weights of this earlier run, or an ONNX model (fine-tuning)
    extra_meta: dict = field(default_factory=dict)


@dataclass
class Fields:
    """Training fields in memory. masks: (F, H, W) bool; xy: list of (N, 2) continuous px."""

    names: list[str]
    masks: np.ndarray
    xy: list[np.ndarray]
    seeds: dict


def load_fields(dirs: Sequence[str | Path], limit_per_dir: int | None = None) -> Fields:
    from .dataset import read_dataset

    names, masks, xys, seeds = [], [], [], {}
    for d in dirs:
        d = Path(d)
        meta = d / "synth.json"
        if meta.is_file():
            seeds[d.name] = json.loads(meta.read_text())
        for rec in read_dataset(d, limit=limit_per_dir):
            names.append(f"{d.name}/{rec.name}")
            masks.append(rec.mask)
            xys.append(rec.xy)
    if not masks:
        raise InputError(f"no training fields in {', '.join(map(str, dirs))}")
    shapes = {m.shape for m in masks}
    if len(shapes) != 1:
        raise InputError(f"training fields must share one size, found {sorted(shapes)}")
    return Fields(names, np.stack(masks), xys, seeds)


def row_spacing_px(masks: Sequence[np.ndarray], limit: int = 300) -> np.ndarray:
    """Row spacing (px) of training masks, measured by the same estimator ``deepway plan``
    uses on a user's field (``scale.estimate_row_spacing``), on up to ``limit`` masks."""
    from ..rows.spacing import estimate_row_spacing

    out = []
    for m in masks[:limit]:
        try:
            out.append(estimate_row_spacing(m).spacing_px)
        except InputError:
            continue
    return np.asarray(out)


def update_metadata(path: str | Path, updates: dict[str, str]) -> None:
    """Set metadata entries of an ONNX model in place (atomically)."""
    import onnx

    from ..atomic import atomic_path

    proto = onnx.load(str(path))
    _set_metadata(proto, updates)
    with atomic_path(path, overwrite=True) as tmp:
        onnx.save(proto, str(tmp))


def _set_metadata(proto, updates: dict) -> None:
    """Merge ``updates`` (values as text) into an ONNX ModelProto's metadata entries."""
    props = {p.key: p.value for p in proto.metadata_props}
    props.update({k: str(v) for k, v in updates.items()})
    del proto.metadata_props[:]
    for key, value in props.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value


_DIHEDRAL = 8


def _transform(mask: np.ndarray, xy: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
    """One of the 8 symmetries of the square, on a (S, S) mask and its continuous-px points."""
    s = mask.shape[0]
    x, y = xy[:, 0], xy[:, 1]
    if t & 1:
        mask = mask[:, ::-1]
        x = s - x
    if t & 2:
        mask = mask[::-1, :]
        y = s - y
    if t & 4:
        mask = mask.T
        x, y = y, x
    return np.ascontiguousarray(mask), np.stack([x, y], axis=1)


def sample_crop(
    rng: np.random.Generator, mask: np.ndarray, xy: np.ndarray, crop: int
) -> tuple[np.ndarray, np.ndarray]:
    """A random crop (2/3 of the time centred near a waypoint) with a random symmetry."""
    h, w = mask.shape
    if crop and crop < min(h, w):
        if len(xy) and rng.random() < 2 / 3:
            cx, cy = xy[rng.integers(len(xy))] + rng.uniform(-crop / 3, crop / 3, 2)
        else:
            cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        x0 = int(np.clip(round(cx - crop / 2), 0, w - crop))
        y0 = int(np.clip(round(cy - crop / 2), 0, h - crop))
        mask = mask[y0 : y0 + crop, x0 : x0 + crop]
        xy = xy - (x0, y0)
        inside = (xy[:, 0] >= 0) & (xy[:, 0] < crop) & (xy[:, 1] >= 0) & (xy[:, 1] < crop)
        xy = xy[inside]
    if mask.shape[0] == mask.shape[1]:
        mask, xy = _transform(mask, xy, int(rng.integers(_DIHEDRAL)))
    return mask, xy


def _pad16(n: int) -> int:
    return -(-n // 16) * 16


def predict_torch(model, masks: Sequence[np.ndarray], k: int):
    """Raw network outputs (3, U_h, U_w) for full masks, in eval mode (float32)."""
    import torch

    outs = []
    modes = [(m, m.training) for m in model.modules()]  # restored after: frozen layers stay frozen
    model.eval()
    with torch.no_grad():
        for m in masks:
            h, w = m.shape
            x = np.zeros((1, 1, _pad16(h), _pad16(w)), np.float32)
            x[0, 0, :h, :w] = m
            outs.append(model(torch.from_numpy(x))[0].numpy()[:, : -(-h // k), : -(-w // k)])
    for module, training in modes:
        module.training = training
    return outs


def load_onnx_weights(model, path: str | Path) -> None:
    """Load an exported model's weights into a DeepWayNet, for fine-tuning the shipped model.

    The export folds each convolution's batch normalisation into the convolution; here the
    folded weights go back into the convolution and the folded bias into the normalisation's
    beta, with running mean 0, variance 1 - eps and gamma 1, so the network in eval mode is
    the exported one. Fine-tune it with the normalisation layers in eval mode
    (``freeze_batchnorm``): their batch statistics were folded away."""
    import onnx
    import torch
    from onnx import numpy_helper

    proto = onnx.load(str(path))
    named = {i.name: numpy_helper.to_array(i) for i in proto.graph.initializer}
    fused = [(named[n.input[1]], named[n.input[2]]) for n in proto.graph.node
             if n.op_type == "Conv" and n.input[1].startswith("onnx::")]
    targets = [model.stem]
    for block in model.blocks:
        targets += [block.conv, block.reduce, block.shortcut]
    targets.append(model.merge)
    if len(fused) != len(targets):
        raise InputError(f"{path}: {len(fused)} folded convolutions, the network has {len(targets)}")
    with torch.no_grad():
        for seq, (w, b) in zip(targets, fused):
            conv, bn = seq[0], seq[1]
            if tuple(conv.weight.shape) != w.shape:
                raise InputError(f"{path}: a convolution of shape {w.shape}, expected {tuple(conv.weight.shape)}")
            conv.weight.copy_(torch.from_numpy(w.copy()))
            bn.weight.fill_(1.0)
            bn.bias.copy_(torch.from_numpy(b.copy()))
            bn.running_mean.zero_()
            bn.running_var.fill_(1.0 - bn.eps)
        state = model.state_dict()
        for name, value in named.items():
            if name in state:
                state[name].copy_(torch.from_numpy(value.copy()))


def _is_onnx(init: str | None) -> bool:
    """Whether a run's ``init`` names an exported ONNX model (else an earlier run, or none)."""
    return bool(init) and str(init).endswith(".onnx")


def freeze_batchnorm(model) -> None:
    """Batch normalisation layers in eval mode (running statistics), the rest unchanged."""
    import torch

    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.eval()


def validate(model, masks, xys, k: int) -> dict[str, float]:
    from ..detect.decode import decode
    from .metrics import average_precision

    per_image = []
    for out, gt in zip(predict_torch(model, masks, k), xys):
        det = decode(out, k, 0.1)
        per_image.append((det.xy, det.conf, gt))
    res = average_precision(per_image, radii=(2, 4, 8))
    return {f"ap{int(r)}": float(res.ap[r]) for r in (2, 4, 8)}


def _save_atomic(obj, path: Path) -> None:
    import torch

    from ..atomic import atomic_path

    with atomic_path(path, overwrite=True) as tmp:
        torch.save(obj, tmp)


def export_onnx(model, path: str | Path, metadata: dict[str, str], overwrite: bool = True) -> None:
    """ONNX (opset 17, dynamic H and W, float32 input 1 x 1 x H x W in [0, 1]) with metadata."""
    import onnx
    import torch

    from ..atomic import atomic_path

    model.eval()
    with atomic_path(path, overwrite=overwrite) as tmp:
        torch.onnx.export(
            model,
            torch.zeros(1, 1, 256, 256),
            str(tmp),
            opset_version=17,
            input_names=["mask"],
            output_names=["waypoints"],
            dynamic_axes={"mask": {0: "batch", 2: "height", 3: "width"}, "waypoints": {0: "batch", 2: "grid_h", 3: "grid_w"}},
            dynamo=False,
        )
        proto = onnx.load(str(tmp))
        _set_metadata(proto, metadata)
        onnx.save(proto, str(tmp))


def train(settings: TrainSettings, resume: bool = False, progress: Callable[[dict], None] | None = None) -> dict:
    """Train (or resume) and export the ONNX model; returns the final metadata."""
    import torch

    from .network import K, DeepWayNet, deepway_loss, encode_targets

    torch.set_num_threads(settings.threads)
    ckpt_dir = CACHE / settings.run
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path = ckpt_dir / "last.pt"

    fields = load_fields(settings.data_dirs)
    n = len(fields.masks)
    order = np.random.default_rng(settings.seed).permutation(n)
    n_val = max(1, int(round(n * settings.val_fraction)))
    val_idx, train_idx = order[:n_val], order[n_val:]
    val_idx = val_idx[: settings.val_images]

    model = DeepWayNet().to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), lr=settings.lr)
    state = {"epoch": 0, "step": 0, "history": [], "seconds": 0.0}
    rng = np.random.default_rng([settings.seed, 1])
    from_onnx = _is_onnx(settings.init)
    if settings.init and not (resume and ckpt_path.is_file()):
        if from_onnx:
            load_onnx_weights(model, settings.init)
        else:
            model.load_state_dict(torch.load(CACHE / settings.init / "best.pt", weights_only=False)["model"])
    if resume and ckpt_path.is_file():
        ck = torch.load(ckpt_path, weights_only=False)
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["opt"])
        state = ck["state"]
        rng.bit_generator.state = ck["rng"]

    total_epochs = settings.epochs + settings.full_epochs
    per_epoch = settings.samples_per_epoch or len(train_idx)
    steps_per_epoch = max(1, per_epoch // settings.batch)
    total_steps = total_epochs * steps_per_epoch

    def lr_at(step: int) -> float:
        if not settings.cosine:
            return settings.lr
        frac = min(1.0, step / max(1, total_steps))
        return settings.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * frac)))

    def checkpoint() -> None:
        _save_atomic({"model": model.state_dict(), "opt": opt.state_dict(), "state": state,
                      "rng": rng.bit_generator.state, "settings": asdict(settings)}, ckpt_path)

    model.train()
    if from_onnx:
        freeze_batchnorm(model)
    last_ckpt = time.time()
    while state["epoch"] < total_epochs:
        epoch = state["epoch"]
        crop = 0 if epoch >= settings.epochs else settings.crop
        batch = settings.batch if crop else max(2, settings.batch // 4)
        t_epoch = time.time()
        losses = []
        done_in_epoch = state.get("step_in_epoch", 0)
        for step_in_epoch in range(done_in_epoch, steps_per_epoch):
            t0 = time.time()
            picks = train_idx[rng.integers(len(train_idx), size=batch)]
            xs, ts = [], []
            for i in picks:
                m, p = sample_crop(rng, fields.masks[i], fields.xy[i], crop)
                xs.append(m.astype(np.float32))
                ts.append(encode_targets(p, m.shape[0], m.shape[1], K))
            x = torch.from_numpy(np.stack(xs)[:, None]).to(memory_format=torch.channels_last)
            tgt = torch.from_numpy(np.stack(ts))
            for g in opt.param_groups:
                g["lr"] = lr_at(state["step"])
            opt.zero_grad(set_to_none=True)
            with torch.autocast("cpu", dtype=torch.bfloat16):
                pred = model(x)
            loss = deepway_loss(pred.float(), tgt)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
            state["step"] += 1
            state["step_in_epoch"] = step_in_epoch + 1
            state["seconds"] += time.time() - t0
            if progress:
                progress({"epoch": epoch + 1, "epochs": total_epochs, "step": step_in_epoch + 1,
                          "steps": steps_per_epoch, "loss": float(np.mean(losses[-50:]))})
            if time.time() - last_ckpt > settings.checkpoint_minutes * 60:
                checkpoint()
                last_ckpt = time.time()
        val = validate(model, fields.masks[val_idx], [fields.xy[i] for i in val_idx], K)
        record = {"epoch": epoch + 1, "loss": float(np.mean(losses)) if losses else None,
                  "seconds": round(time.time() - t_epoch, 1), "crop": crop, **val}
        state["history"].append(record)
        state["epoch"] = epoch + 1
        state["step_in_epoch"] = 0
        checkpoint()
        last_ckpt = time.time()
        best_path = ckpt_dir / "best.pt"
        best = max(state["history"], key=lambda r: (r["ap4"], r["ap8"]))
        if best is record:
            _save_atomic({"model": model.state_dict(), "record": record}, best_path)
        if progress:
            progress({"epoch_done": record})
        (ckpt_dir / "history.json").write_text(json.dumps(state["history"], indent=1))

    return export_run(settings.run, settings.out, fields=fields, train_count=len(train_idx))


INHERITED = ("deepway.conf_threshold", "deepway.suppression_px", "deepway.target_spacing_px")


def _inherited(init: str | None) -> dict[str, str]:
    """The settings measured for the ONNX model a run was fine-tuned from (t_c, d_c, the target
    spacing), carried over until they are measured again for the new weights
    (``update_metadata``); nothing for a run started from scratch or from a run."""
    if not _is_onnx(init) or not Path(init).is_file():
        return {}
    import onnx

    props = {p.key: p.value for p in onnx.load(str(init)).metadata_props}
    return {k: props[k] for k in INHERITED if k in props}


def export_run(run: str, out: str | Path, fields: Fields | None = None, train_count: int | None = None,
               overwrite: bool = True) -> dict:
    """Export the best checkpoint of a run (by validation AP@4, then AP@8) to ONNX with metadata.

    Works on a finished or a running/interrupted run: it reads ``best.pt`` and ``last.pt`` of
    ``~/.cache/deepway/<run>``; the row spacing range is measured on the run's training data.
    """
    import torch

    from .. import __version__
    from .network import K, DeepWayNet, count_parameters

    ckpt_dir = CACHE / run
    if not (ckpt_dir / "best.pt").is_file():
        raise InputError(f"run {run} has no finished epoch yet ({ckpt_dir})")
    last = torch.load(ckpt_dir / "last.pt", weights_only=False)
    settings = TrainSettings(**last["settings"])
    state = last["state"]
    best_ck = torch.load(ckpt_dir / "best.pt", weights_only=False)
    best = best_ck["record"]
    model = DeepWayNet()
    model.load_state_dict(best_ck["model"])
    if fields is None:
        fields = load_fields(settings.data_dirs, limit_per_dir=150)
    spacing = row_spacing_px(list(fields.masks))
    meta = {
        "deepway.k": K,
        "deepway.input": "float32 1x1xHxW, occupied (row) = 1.0, background = 0.0; H, W padded to multiples of 16",
        "deepway.output": "1x3x(H/8)x(W/8): [P(u) sigmoid, dx tanh, dy tanh], decode y = k (cell + (d + 1) / 2)",
        "deepway.placement": settings.placement,
        "deepway.row_spacing_px_min": f"{np.percentile(spacing, 5):.2f}",
        "deepway.row_spacing_px_median": f"{np.median(spacing):.2f}",
        "deepway.row_spacing_px_max": f"{np.percentile(spacing, 95):.2f}",
        "deepway.row_spacing_estimator": "deepway_gis.rows.spacing.estimate_row_spacing on training masks",
        "deepway.train_data": json.dumps({"dirs": [Path(d).name for d in settings.data_dirs],
                                          "fields": train_count, "synth": fields.seeds}),
        "deepway.train_settings": json.dumps({k: v for k, v in asdict(settings).items() if k not in ("data_dirs", "out")}),
        "deepway.train_seconds": f"{state['seconds']:.0f}",
        "deepway.train_steps": str(state["step"]),
        "deepway.epoch": str(best["epoch"]),
        "deepway.val_ap": json.dumps({k: round(best[k], 4) for k in ("ap2", "ap4", "ap8")}),
        "deepway.parameters": str(count_parameters(model)),
        "deepway.code_version": __version__,
        **_inherited(settings.init),
        **{f"deepway.{k}": str(v) for k, v in settings.extra_meta.items()},
    }
    export_onnx(model, out, meta, overwrite=overwrite)
    return meta
