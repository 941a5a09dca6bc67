"""The Retrain panel: fine-tune a checkpoint on the exported labels in the background (``annotate.retrain``).

Start (from the last export, or the export folder when it holds one), a progress bar and the
log's tail while it runs, Cancel; when it finishes the new checkpoint joins the ``Model`` choice
(used by ``Propose from model`` and as the next run's base) with its validation numbers beside
the base's. Runs go to ``<project>/runs/retrain_<n>`` (a new folder each time: runs are kept).
"""

from __future__ import annotations

import threading
from pathlib import Path

import viser

from nocs_studio.errors import NocsError

RUNS_DIR = "runs"


def _numbers(metrics: dict | None) -> str:
    if not metrics:
        return "-"
    return ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in list(metrics.items())[:4])


class RetrainPanel:
    """The Retrain panel of an ``AnnotationApp`` (which it reads the project, export and checkpoint from).

    Args:
        server: the viser server.
        app: the annotation app.
        poll_s: how often the job's progress is read while it runs.
    """

    def __init__(self, server: viser.ViserServer, *, app, poll_s: float = 1.0):
        self.app = app
        self.poll_s = poll_s
        self.job = None
        self._stopped = threading.Event()
        self._watcher: threading.Thread | None = None
        gui = server.gui
        initial = [str(app.checkpoint)] if app.checkpoint is not None else ["(none)"]
        with gui.add_folder("Retrain", expand_by_default=False):
            self.model = gui.add_dropdown("Model", initial, initial_value=initial[0],
                                          hint="the checkpoint proposals come from and retraining starts from")
            self.steps = gui.add_number("Steps", initial_value=200, min=1, step=1)
            self.camera = gui.add_text("CAMERA data", initial_value="",
                                       hint="CAMERA-layout data to mix in (empty: generate a small split once)")
            self.start_button = gui.add_button("Start retraining", icon=viser.Icon.PLAYER_PLAY,
                                               disabled=app.checkpoint is None)
            self.cancel_button = gui.add_button("Cancel retraining", icon=viser.Icon.PLAYER_STOP, disabled=True)
            self.progress = gui.add_progress_bar(0.0, visible=False)
            self.status = gui.add_markdown("" if app.checkpoint is not None else "start with --model CKPT to retrain")
            self.log = gui.add_markdown("")
        self.start_button.on_click(lambda _e: self.start_reported())
        self.cancel_button.on_click(lambda _e: self.cancel())
        self.model.on_update(lambda _e: self._choose(str(self.model.value)))

    def _choose(self, value: str) -> None:
        if value != "(none)":
            self.app.set_checkpoint(value)

    def _export_dir(self) -> Path:
        last = self.app.last_export
        if last is not None:
            return Path(last.root)
        folder = Path(str(self.app.export_panel.folder.value)).expanduser()
        if (folder / "real").is_dir():
            return folder
        raise NocsError("export the labels first (the Export panel): retraining reads the export")

    def _next_run(self) -> Path:
        runs = self.app.session.project_dir / RUNS_DIR
        n = 1
        while (runs / f"retrain_{n}").exists():
            n += 1
        return runs / f"retrain_{n}"

    def start_reported(self) -> None:
        """``start``, with errors shown in the panel."""
        try:
            self.start()
        except NocsError as error:
            self.status.content = f"**error**: {error}"

    def start(self, **options):
        """Start a job from the chosen model on the export; ``options`` go to ``RetrainJob.start``."""
        from annotate.retrain import RetrainJob

        if self.job is not None and self.job.state == "running":
            raise NocsError("a retraining job is already running")
        if self.app.checkpoint is None:
            raise NocsError("no model to start from: start with --model CKPT")
        camera = str(self.camera.value).strip() or None
        options.setdefault("steps", int(self.steps.value))
        self.job = RetrainJob.start(self._export_dir(), self.app.checkpoint, self._next_run(), camera_data=camera,
                                    **options)
        self.start_button.disabled, self.cancel_button.disabled = True, False
        self.progress.value, self.progress.visible = 0.0, True
        self.status.content = f"retraining into `{self.job.out_dir}`..."
        self._watcher = threading.Thread(target=self._watch, name="retrain-watch", daemon=True)
        self._watcher.start()
        return self.job

    def cancel(self) -> None:
        """Cancel the running job (the base checkpoint and earlier runs stay)."""
        if self.job is not None and self.job.state == "running":
            self.job.cancel()
            self.update()

    def _watch(self) -> None:
        while not self._stopped.wait(self.poll_s):
            if not self.update():
                return

    def update(self) -> bool:
        """Show the job's progress and log tail; on its end, its outcome. Returns whether it still runs."""
        job = self.job
        if job is None:
            return False
        progress = job.progress()
        self.progress.value = 100.0 * progress.fraction
        tail = job.log_tail(6)
        self.log.content = "```\n" + "\n".join(tail) + "\n```" if tail else ""
        if job.state == "running":
            loss = "" if progress.loss is None else f", loss {progress.loss:.3f}"
            self.status.content = f"{progress.phase}: step {progress.step}/{progress.total}{loss}"
            return True
        self.progress.visible = False
        self.start_button.disabled, self.cancel_button.disabled = False, True
        if job.state == "finished" and job.checkpoint is not None:
            metrics = job.metrics() or {}
            options = [o for o in self.model.options if o != "(none)"] + [str(job.checkpoint)]
            self.model.options = options
            self.status.content = (f"finished: new checkpoint `{job.checkpoint}`  \nvalidation"
                                   f"{' (on the export itself)' if metrics.get('val_is_train') else ''}: new "
                                   f"{_numbers(metrics.get('new'))}; base {_numbers(metrics.get('base'))}")
        else:
            self.status.content = f"{job.state}: {job.message}"
        return False

    def stop(self) -> None:
        """Stop watching and cancel a running job (the server is going away)."""
        self._stopped.set()
        if self.job is not None and self.job.state == "running":
            self.job.cancel()
