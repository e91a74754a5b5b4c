"""The Tune folder of the side panel: run a small study of the live scene and apply a point."""

from __future__ import annotations

import viser

from app.session import Session
from app.tuning import TuneJob, Tuner, patch_of


def label(point: dict) -> str:
    """How a Pareto point reads in the picker: its trial and its three objectives."""
    m = point["metrics"]
    return (
        f"#{point['number']} m {m['mean_manipulability']:.3f} · gaze {m['mean_gaze_distance']:.3f} m"
        f" · dev {m['max_deviation']:.3f} m"
    )


class TunePanel:
    """Trials, a Run button, the study's progress, its Pareto front and an Apply button.

    Args:
        server: the Viser server.
        session: the live session a chosen point is applied to.
        tuner: the studies (shared with ``POST /api/tune``).
    """

    def __init__(self, server: viser.ViserServer, session: Session, tuner: Tuner):
        self.session, self.tuner, self.gui = session, tuner, server.gui
        self.job: TuneJob | None = None
        self.shown: tuple = ()
        with self.gui.add_folder("Tune", expand_by_default=False):
            self.gui.add_markdown(
                "<small>Searches α, β, T_ρ, Q_low and the max deviation on the current scene, for high "
                "manipulability, a short gaze distance and a small deviation, ending on the goal without "
                "fallbacks. Runs offline in one worker process.</small>"
            )
            self.trials = self.gui.add_slider("trials", 8, 200, 8, 40)
            self.gui.add_button("Run study").on_click(lambda _: self._run())
            self.progress = self.gui.add_progress_bar(0.0, animated=False)
            self.text = self.gui.add_markdown("")
            self.point = self.gui.add_dropdown("Pareto point", ("—",))
            self.gui.add_button("Apply to the sliders").on_click(lambda _: self._apply())
            self.image = None

    def _run(self) -> None:
        self.job = self.tuner.start(int(self.trials.value))
        self.shown = ()

    def _apply(self) -> None:
        if self.job is None or self.point.value == "—":
            return
        status = self.job.status()
        chosen = next((p for p in status["pareto"] if label(p) == self.point.value), None)
        if chosen is not None:
            self.session.patch_params(patch_of(chosen["params"], self.session.dt))

    def refresh(self) -> None:
        """Shows the running study's progress and front (~10 Hz, from the viewer)."""
        if self.job is None:
            return
        status = self.job.status()
        self.progress.value = 100.0 * status["done"] / status["total"]
        eta = f", {status['eta_s']:.0f} s left" if status["eta_s"] else ""
        text = f"**{status['state']}**: {status['done']}/{status['total']} trials{eta}"
        if status["error"]:
            text += f"\n\n⚠ {status['error']}"
        self.text.content = text
        labels = tuple(label(p) for p in status["pareto"])
        if labels and labels != self.shown:
            self.point.options = labels
            if status["best"]:
                self.point.value = label(status["best"])
            self.shown = labels
        if status["state"] == "done" and self.image is None:
            figure = self.job.pareto_image()
            if figure is not None:
                with self.gui.add_folder("Pareto front", expand_by_default=True):
                    self.image = self.gui.add_image(figure, format="png")
