"""Retraining on the annotated data: a background fine-tuning job with progress, log tail and cancel.

API (used by the viewer's "Retrain" action):

- ``RetrainJob.start(export_dir, base_checkpoint, out_dir, *, camera_data=None, steps=200,
  real_weight=1.0, camera_weight=3.0, val=None, ...) -> RetrainJob``: checks the inputs, then works
  in the background;
- ``job.state`` (``running`` / ``finished`` / ``failed`` / ``cancelled``), ``job.message``,
  ``job.progress()`` (``RetrainProgress``: phase, step / total, loss, validation numbers),
  ``job.log_tail(n)``, ``job.cancel()``, ``job.wait(timeout)``;
- once finished: ``job.checkpoint`` (the new weights) and ``job.metrics()`` (``{"new": ...,
  "base": ...}``: the validation numbers of the new checkpoint and of the base one, on the same
  validation data).

What the job runs, each as a subprocess of this Python in its own process group (so ``cancel``
ends it and whatever it started, and a crash there cannot take the viewer with it):

1. without ``camera_data``: ``nocs-studio generate --split train`` of ``camera_frames`` CAMERA-engine
   frames into a cache folder of the project (``cache_dir/camera_train``), once: a complete cache
   carries a marker and is reused; an interrupted one is completed by the next job (the generator
   skips finished frames);
2. ``nocs-studio train --init-weights BASE --real EXPORT --camera CAMERA --config RUN.json`` into
   ``out_dir``: one stage of ``steps`` steps at the base preset's final learning rate (fine-tuning
   from trained weights, no warm-up), the sources mixed ``camera_weight : real_weight`` (the
   paper's CAMERA:REAL = 3:1 by default), the model built as the base checkpoint's (its config's
   differences from the preset are the run's ``model_overrides``), validation at the end;
3. the base checkpoint's validation on the same data, once: cached in ``cache_dir`` by the
   checkpoint's and the data's identity (path, size, modification time) and the frame count.

Progress comes from the run's ``train_log.jsonl``; the log tail from the subprocesses' output
(``out_dir/retrain.log``). ``out_dir`` must be new or empty: a job never writes over an earlier
run, and it only reads the base checkpoint and the data. Without ``val`` the job validates on the
export itself (``metrics()["val_is_train"]`` says so): a number to compare the two checkpoints by,
not a held-out score.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from nocs_studio.errors import DataError, NocsError
from nocs_studio.io.atomic import atomic_write_text

RUN_CONFIG = "retrain_config.json"
JOB_LOG = "retrain.log"
CAMERA_CACHE = "camera_train"
COMPLETE_MARKER = ".complete"
STATES = ("running", "finished", "failed", "cancelled")


@dataclass(frozen=True)
class RetrainProgress:
    """Where a job is.

    Attributes:
        phase: ``generate`` (CAMERA data), ``train``, ``validate`` (the base checkpoint), ``done``.
        step / total: training steps done and planned.
        loss: the last logged training loss (None before the first log line).
        val: the new checkpoint's validation numbers once logged, else None.
    """

    phase: str
    step: int
    total: int
    loss: float | None
    val: dict | None

    @property
    def fraction(self) -> float:
        """Training progress in [0, 1] (for a progress bar)."""
        return min(1.0, self.step / self.total) if self.total else 0.0


def _model_overrides(checkpoint: Path) -> tuple[str, dict]:
    """``(preset, fields that differ from the preset)`` of a checkpoint's model config."""
    from nocs_studio.model.checkpoint import read_checkpoint
    from nocs_studio.model.config import model_config

    config = read_checkpoint(checkpoint)["config"]
    mine, preset = config.to_dict(), model_config(config.preset).to_dict()
    return config.preset, {k: v for k, v in mine.items() if k != "preset" and preset.get(k) != v}


def _identity(path: Path) -> list:
    stat = path.stat()
    return [os.fspath(path.resolve()), stat.st_size, stat.st_mtime_ns]


def _read_log(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    entries = []
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            entries.append(json.loads(line))
        except ValueError:  # a line being written
            continue
    return entries


class RetrainJob:
    """A fine-tuning job running in the background (use ``RetrainJob.start``; see the module docstring)."""

    def __init__(self, *, export_dir: Path, base_checkpoint: Path, out_dir: Path, camera_data: Path | None,
                 cache_dir: Path, steps: int, val: Path, val_is_train: bool, val_frames: int, camera_frames: int,
                 camera_scale: float, device: str, threads: int | None):
        self.export_dir, self.base_checkpoint, self.out_dir = export_dir, base_checkpoint, out_dir
        self.camera_data, self.cache_dir = camera_data, cache_dir
        self.steps, self.val, self.val_is_train, self.val_frames = steps, val, val_is_train, val_frames
        self.camera_frames, self.camera_scale = camera_frames, camera_scale
        self.device, self.threads = device, threads
        self._state, self._message, self._phase = "running", "starting", "generate"
        self._process: subprocess.Popen | None = None
        self._cancelled = False
        self._lock = threading.Lock()
        self._base_metrics: dict | None = None
        self._thread = threading.Thread(target=self._run, name=f"retrain {out_dir.name}", daemon=True)

    # -- starting ---------------------------------------------------------------------------------

    @classmethod
    def start(
        cls,
        export_dir: str | os.PathLike,
        base_checkpoint: str | os.PathLike,
        out_dir: str | os.PathLike,
        *,
        camera_data: str | os.PathLike | None = None,
        steps: int = 200,
        real_weight: float = 1.0,
        camera_weight: float = 3.0,
        val: str | os.PathLike | None = None,
        val_frames: int = 20,
        lr: float | None = None,
        batch_size: int | None = None,
        cache_dir: str | os.PathLike | None = None,
        camera_frames: int = 40,
        camera_scale: float = 0.5,
        device: str = "auto",
        threads: int | None = None,
    ) -> RetrainJob:
        """Check the inputs, write the run's config, and start the job in the background.

        Args:
            export_dir: the annotation export (``AnnotationSession.export``), or any REAL-layout data.
            base_checkpoint: the checkpoint to fine-tune (only read).
            out_dir: the new run's folder (must not exist or be empty).
            camera_data: CAMERA-layout data to mix in; None: generate (and cache) a small split.
            steps: fine-tuning steps.
            real_weight / camera_weight: sampling weights of the export and the CAMERA data.
            val: validation data with GT poses (default: the export itself).
            val_frames: validation frames (the first ones).
            lr: the learning rate (default: the base preset's final stage's).
            batch_size: images per step (default: the preset's).
            cache_dir: where generated CAMERA data and the base checkpoint's validation are cached
                (default: ``out_dir``'s parent, e.g. the project's runs folder).
            camera_frames / camera_scale: size of the generated CAMERA split (scale 0.5: 320x240,
                the ``cpu`` preset's input).
            device: the training device (``auto``, ``cpu``, ``cuda``...).
            threads: torch CPU threads of the training process (default: its own default).

        Raises:
            DataError: a missing input, an unreadable checkpoint, or an ``out_dir`` in use.
            NocsError: bad numbers.
        """
        from nocs_studio.train.config import TRAIN_PRESETS

        export, base, out = Path(export_dir), Path(base_checkpoint), Path(out_dir)
        if not export.is_dir():
            raise DataError(export, "export folder not found")
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise DataError(out, "exists and is not empty: choose a new folder for the run (earlier runs are kept)")
        camera = None if camera_data is None else Path(camera_data)
        if camera is not None and not camera.is_dir():
            raise DataError(camera, "CAMERA data folder not found")
        val_path = export if val is None else Path(val)
        if not val_path.is_dir():
            raise DataError(val_path, "validation data folder not found")
        if steps < 1 or val_frames < 1 or camera_frames < 1:
            raise NocsError(f"steps, val_frames and camera_frames must be at least 1, got {steps}, {val_frames}, "
                            f"{camera_frames}")
        if not (real_weight > 0 and camera_weight > 0):
            raise NocsError(f"real_weight and camera_weight must be positive, got {real_weight}, {camera_weight}")
        preset, overrides = _model_overrides(base)  # DataError for an unreadable checkpoint
        cache = Path(cache_dir) if cache_dir is not None else out.resolve().parent
        camera_path = camera if camera is not None else cache / CAMERA_CACHE
        schedule = TRAIN_PRESETS[preset]
        config = {
            "preset": preset,
            "model_overrides": overrides,
            "sources": [{"path": os.fspath(export.resolve()), "kind": "real", "weight": float(real_weight)},
                        {"path": os.fspath(camera_path.resolve()), "kind": "camera", "weight": float(camera_weight)}],
            "val": os.fspath(val_path.resolve()),
            "val_frames": int(val_frames),
            "val_every": 0,
            "stages": [{"layers": "all", "lr": float(lr if lr is not None else schedule.stages[-1].lr),
                        "steps": int(steps)}],
            "warmup_steps": 0,
            "log_every": max(1, int(steps) // 50),
            "checkpoint_every": int(steps),
            "init_weights": os.fspath(base.resolve()),
        }
        if batch_size is not None:
            config["batch_size"] = int(batch_size)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / RUN_CONFIG, json.dumps(config, indent=1) + "\n")
        job = cls(export_dir=export, base_checkpoint=base, out_dir=out, camera_data=camera, cache_dir=cache,
                  steps=int(steps), val=val_path, val_is_train=val is None, val_frames=int(val_frames),
                  camera_frames=int(camera_frames), camera_scale=float(camera_scale), device=device,
                  threads=threads)
        job._thread.start()
        return job

    # -- state ------------------------------------------------------------------------------------

    @property
    def state(self) -> str:
        """``running``, ``finished``, ``failed`` or ``cancelled``."""
        return self._state

    @property
    def message(self) -> str:
        """What the job is doing, or why it ended."""
        return self._message

    @property
    def log_path(self) -> Path:
        """The subprocesses' output."""
        return self.out_dir / JOB_LOG

    @property
    def train_log_path(self) -> Path:
        return self.out_dir / "train_log.jsonl"

    @property
    def pid(self) -> int | None:
        """The process id (and process group) of the running subprocess, or None between and after them."""
        process = self._process
        return process.pid if process is not None and process.poll() is None else None

    @property
    def checkpoint(self) -> Path | None:
        """The new weights (``model.pt``) once the job finished, else None."""
        path = self.out_dir / "model.pt"
        return path if self._state == "finished" and path.is_file() else None

    def progress(self) -> RetrainProgress:
        """Phase, steps, last loss and the validation numbers so far (read from the run's log)."""
        step, loss, val = 0, None, None
        for entry in _read_log(self.train_log_path):
            if entry.get("event") == "val":
                val = {k: v for k, v in entry.items() if k not in ("step", "event", "protocol")}
            elif "loss" in entry:
                step, loss = int(entry["step"]), float(entry["loss"])
        return RetrainProgress(self._phase, step, self.steps, loss, val)

    def log_tail(self, n: int = 20) -> list[str]:
        """The last ``n`` lines the job's subprocesses printed (progress bars' carriage returns split)."""
        if not self.log_path.is_file():
            return []
        text = self.log_path.read_text(encoding="utf-8", errors="replace").replace("\r", "\n")
        return [line for line in text.splitlines() if line.strip()][-n:]

    def metrics(self) -> dict | None:
        """``{"new": {...}, "base": {...}, "val": path, "val_is_train": bool}`` once finished, else None."""
        if self._state != "finished":
            return None
        return {"new": self.progress().val, "base": self._base_metrics, "val": os.fspath(self.val),
                "val_is_train": self.val_is_train}

    def wait(self, timeout: float | None = None) -> str:
        """Wait for the job to end (or ``timeout`` seconds); returns the state."""
        self._thread.join(timeout)
        return self._state

    def cancel(self) -> None:
        """Stop the job: its running subprocess group is terminated (killed after 10 s)."""
        with self._lock:
            self._cancelled = True
            process = self._process
        if process is not None and process.poll() is None:
            _signal_group(process, signal.SIGTERM)
            try:
                process.wait(10)
            except subprocess.TimeoutExpired:
                _signal_group(process, signal.SIGKILL)
        self._thread.join(30)

    # -- the work ---------------------------------------------------------------------------------

    def _command(self, *args: str) -> list[str]:
        return [sys.executable, "-m", "nocs_studio.cli", *args]

    def _run_step(self, phase: str, message: str, command: list[str]) -> bool:
        """Run one subprocess to its end; False when it failed or the job was cancelled."""
        with self._lock:
            if self._cancelled:
                return False
            self._phase, self._message = phase, message
            with open(self.log_path, "a", encoding="utf-8") as log:
                log.write(f"$ {' '.join(command)}\n")
                log.flush()
                self._process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                                                 stdin=subprocess.DEVNULL, start_new_session=True)
        code = self._process.wait()
        if self._cancelled:
            return False
        if code != 0:
            tail = self.log_tail(1)
            self._finish("failed", f"{message} failed (exit {code}): {tail[-1] if tail else 'no output'}")
            return False
        return True

    def _finish(self, state: str, message: str) -> None:
        self._state, self._message, self._phase = state, message, "done"

    def _run(self) -> None:
        try:
            if self._work():
                self._finish("finished", f"trained {self.steps} steps: {self.out_dir / 'model.pt'}")
            elif self._cancelled:
                self._finish("cancelled", "cancelled")
        except Exception as error:  # the job's thread must end in a state, whatever went wrong
            self._finish("failed", f"{type(error).__name__}: {error}")

    def _work(self) -> bool:
        camera = self.camera_data
        if camera is None:
            camera = self.cache_dir / CAMERA_CACHE
            if not (camera / COMPLETE_MARKER).is_file():
                command = self._command("generate", os.fspath(camera), "--split", "train", "--count",
                                        str(self.camera_frames), "--scale", f"{self.camera_scale:g}")
                if not self._run_step("generate", f"generating {self.camera_frames} CAMERA frames", command):
                    return False
                atomic_write_text(camera / COMPLETE_MARKER, json.dumps({"frames": self.camera_frames,
                                                                         "scale": self.camera_scale}) + "\n")
        command = self._command("train", "--out", os.fspath(self.out_dir), "--config",
                                os.fspath(self.out_dir / RUN_CONFIG), "--device", self.device)
        if self.threads is not None:
            command += ["--threads", str(self.threads)]
        if not self._run_step("train", f"fine-tuning {self.steps} steps", command):
            return False
        self._base_metrics = self._base_validation()
        return self._base_metrics is not None

    def _base_validation(self) -> dict | None:
        """The base checkpoint's validation numbers on ``val`` (cached: computed once per checkpoint and data)."""
        key = json.dumps([_identity(self.base_checkpoint), _identity(self.val), self.val_frames])
        cache = self.cache_dir / "val_cache" / f"{hashlib.sha256(key.encode()).hexdigest()[:16]}.json"
        if cache.is_file():
            try:
                return json.loads(cache.read_text(encoding="utf-8"))["metrics"]
            except (ValueError, KeyError):
                pass  # a damaged cache entry: compute it again
        command = [sys.executable, "-m", "annotate.retrain", "validate", os.fspath(self.base_checkpoint),
                   os.fspath(self.val), str(self.val_frames), os.fspath(cache), key]
        if self.threads is not None:
            command.append(str(self.threads))
        if not self._run_step("validate", "validating the base checkpoint", command):
            return None
        return json.loads(cache.read_text(encoding="utf-8"))["metrics"]


def _signal_group(process: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(process.pid, sig)  # its own session: the group is the job's and nothing else's
    except ProcessLookupError:
        pass


def _validate_main(argv: list[str]) -> int:
    """``python -m annotate.retrain validate CKPT VAL FRAMES OUT KEY [THREADS]``: a checkpoint's validation to JSON."""
    import torch

    from nocs_studio.model.checkpoint import load_checkpoint
    from nocs_studio.train.validate import Validator

    checkpoint, val, frames, out, key = argv[:5]
    if len(argv) > 5:
        torch.set_num_threads(int(argv[5]))
    try:
        model = load_checkpoint(checkpoint).model
        metrics = Validator(val, frames=int(frames))(model)
    except NocsError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    atomic_write_text(out, json.dumps({"key": key, "checkpoint": checkpoint, "metrics": metrics,
                                       "time": time.time()}) + "\n")
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] != ["validate"]:
        raise SystemExit("usage: python -m annotate.retrain validate CKPT VAL FRAMES OUT KEY [THREADS]")
    raise SystemExit(_validate_main(sys.argv[2:]))
