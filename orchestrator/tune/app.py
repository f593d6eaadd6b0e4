"""The tuning page: Panel widgets and Bokeh plots over :mod:`.model`, one state per browser tab.

:func:`create_page` builds one session's page. Every change of a control asks for a new run;
runs go to a single worker thread of that session (never the page's event thread), and a run
that is already superseded by a later change when the worker reaches it is skipped, so dragging
a control never queues up work. A run the FMUs or the validation refuse leaves the last good
result on screen with the refusal's message above it.
"""

from __future__ import annotations

import concurrent.futures
import io
import itertools
import threading
from dataclasses import replace

import numpy as np
import panel as pn
from bokeh.models import ColumnDataSource, Range1d, Span
from bokeh.plotting import figure

from fmus.trajectory_generator import SHAPERS

from ..errors import RobotrackError, SimulationError
from ..files import csv_text
from ..measure.metrics import measured_position
from ..system.description import ALGORITHMS
from ..system.track import INCH
from .model import PLANTS, Evaluation, Evaluator, Settings, scenario_toml

MM = 1e3
#: the paper's values, marked beside the controls
PAPER_MARKS = {
    "kp": "paper: 320",
    "kd": "paper: 0.96 s, retuned 1.92 s",
    "ki": "paper: 1.5",
    "smoother_time_constant": "paper: 0.05 s",
    "distance": "paper: 17.5 in",
    "max_velocity": "paper: 30 in/s",
    "max_acceleration": "paper: 100 in/s^2",
    "max_jerk": "paper: 20000 in/s^3",
}


def _fmt(value, unit: str, scale: float = 1.0, digits: int = 4) -> str:
    return "n/a" if value is None else f"{value * scale:.{digits}f} {unit}"


def _change(value, baseline, unit: str = "", scale: float = 1.0, relative: bool = True) -> str:
    """The change from the baseline: in % of it, or (a signed quantity) the difference."""
    if value is None or baseline is None:
        return ""
    if not relative:
        return f"{(value - baseline) * scale:+.4f} {unit}"
    if baseline == 0:
        return ""
    return f"{100 * (value / baseline - 1):+.1f} %"


class Page:
    """One browser tab: its settings, its worker, its plots."""

    def __init__(self, initial: Settings, native: bool = False):
        self.settings = initial
        self.baseline: Evaluation | None = None
        self.last: Evaluation | None = None
        self._generation = itertools.count(1)
        self._wanted = 0
        self._lock = threading.Lock()
        self._worker = concurrent.futures.ThreadPoolExecutor(
            max_workers=1, thread_name_prefix="robotrack-tune"
        )
        self._evaluator = Evaluator(native)  # the FMUs stay loaded between the runs of this tab
        self._build_widgets()
        self._build_plots()
        self.layout = self._layout()

    # --- controls ------------------------------------------------------------------------------

    def _number(self, name: str, label: str, value: float, step: float, css: str):
        mark = PAPER_MARKS.get(name)
        widget = pn.widgets.FloatInput(
            name=f"{label} ({mark})" if mark else label, value=value, step=step, css_classes=[css], width=230
        )
        widget.param.watch(lambda event: self.changed(), "value")
        return widget

    def _build_widgets(self):
        s = self.settings
        self.kp = self._number("kp", "KP", s.kp, 10.0, "kp-input")
        self.kd = self._number("kd", "KD [s]", s.kd, 0.02, "kd-input")
        self.ki = self._number("ki", "KI", s.ki, 0.1, "ki-input")
        self.convention = pn.widgets.Select(
            name="gain convention (galil: 4 KP, 4 KD/T, KI/2; a Galil KD register is KD/T)",
            options=["galil", "textbook"], value=s.gain_convention, css_classes=["convention-input"],
            width=230,
        )  # fmt: skip
        self.shaper = pn.widgets.Select(
            name="shaper", options=list(SHAPERS), value=s.shaper, css_classes=["shaper-input"], width=230
        )
        self.tau = self._number(
            "smoother_time_constant", "smoother tau [s]", s.smoother_time_constant, 0.005, "tau-input"
        )
        self.frequency = self._number(
            "shaper_frequency", "ZV/ZVD frequency [rad/s]", s.shaper_frequency, 1.0, "frequency-input"
        )
        self.damping = self._number(
            "shaper_damping", "ZV/ZVD damping ratio", s.shaper_damping, 0.01, "damping-input"
        )
        self.distance = self._number("distance", "distance [in]", s.distance / INCH, 0.5, "distance-input")
        self.velocity = self._number(
            "max_velocity", "max velocity [in/s]", s.max_velocity / INCH, 1.0, "velocity-input"
        )
        self.acceleration = self._number(
            "max_acceleration",
            "max acceleration [in/s^2]",
            s.max_acceleration / INCH,
            10.0,
            "acceleration-input",
        )
        self.jerk = self._number("max_jerk", "max jerk [in/s^3]", s.max_jerk / INCH, 1000.0, "jerk-input")
        self.plant = pn.widgets.RadioButtonGroup(
            name="plant", options=list(PLANTS), value=s.plant, css_classes=["plant-input"]
        )
        self.step = self._number(
            "step_size", "communication step [s] (servo: 1 ms)", s.step_size, 0.0005, "step-input"
        )
        self.algorithm = pn.widgets.Select(
            name="algorithm",
            options=list(ALGORITHMS),
            value=s.algorithm,
            css_classes=["algorithm-input"],
            width=230,
        )
        for widget in (self.convention, self.shaper, self.plant, self.algorithm):
            widget.param.watch(lambda event: self.changed(), "value")
        self.message = pn.pane.Alert("", alert_type="danger", visible=False, css_classes=["refusal"])
        self.status = pn.pane.Markdown("", css_classes=["status"])
        self.metrics = pn.pane.HTML("", css_classes=["metrics"])
        self.loop = pn.pane.HTML("", css_classes=["loop"])
        self.download_scenario = pn.widgets.FileDownload(
            callback=self._scenario_file, filename="tuned.toml", label="scenario TOML", button_type="primary",
            css_classes=["download-scenario"],
        )  # fmt: skip
        self.download_csv = pn.widgets.FileDownload(
            callback=self._csv_file, filename="run.csv", label="last run's CSV", css_classes=["download-csv"]
        )

    def read_settings(self) -> Settings:
        return replace(
            self.settings,
            kp=self.kp.value, kd=self.kd.value, ki=self.ki.value, gain_convention=self.convention.value,
            shaper=self.shaper.value, smoother_time_constant=self.tau.value,
            shaper_frequency=self.frequency.value, shaper_damping=self.damping.value,
            distance=_inches(self.distance.value), max_velocity=_inches(self.velocity.value),
            max_acceleration=_inches(self.acceleration.value), max_jerk=_inches(self.jerk.value),
            plant=self.plant.value, step_size=self.step.value, algorithm=self.algorithm.value,
        )  # fmt: skip

    # --- plots ---------------------------------------------------------------------------------

    def _build_plots(self):
        self.sources = {
            key: ColumnDataSource({"t": [], "y": []})
            for key in ("command", "measured", "effector", "error", "torque", "residual", "residual_effector",
                        "baseline_measured", "baseline_residual")
        }  # fmt: skip

        def panel(title, y_label):
            plot = figure(title=title, height=250, sizing_mode="stretch_width", x_axis_label="time [s]",
                          y_axis_label=y_label, tools="pan,box_zoom,wheel_zoom,reset,save")  # fmt: skip
            plot.toolbar.logo = None
            return plot

        self.position = panel("Commanded vs measured position", "track position [in]")
        self.position.line("t", "y", source=self.sources["command"], color="black", line_dash="dashed",
                           legend_label="command")  # fmt: skip
        self.position.line("t", "y", source=self.sources["baseline_measured"], color="#bbbbbb", line_width=3,
                           legend_label="baseline: encoder")  # fmt: skip
        self.position.line("t", "y", source=self.sources["measured"], color="#1f77b4", legend_label="encoder")
        self.position.line(
            "t", "y", source=self.sources["effector"], color="#d62728", legend_label="end-effector"
        )
        self.error = panel("Following error (command - encoder)", "error [mm]")
        self.error.line("t", "y", source=self.sources["error"], color="#1f77b4")
        self.torque = panel("Motor torque (servo output)", "torque [N.m]")
        self.torque.line("t", "y", source=self.sources["torque"], color="#2ca02c")
        self.residual = panel("Residual vibration after motion completion", "position - target [mm]")
        self.residual.xaxis.axis_label = "time after completion [s]"
        self.residual.line("t", "y", source=self.sources["baseline_residual"], color="#bbbbbb", line_width=3,
                           legend_label="baseline: encoder")  # fmt: skip
        self.residual.line("t", "y", source=self.sources["residual"], color="#1f77b4", legend_label="encoder")
        self.residual.line("t", "y", source=self.sources["residual_effector"], color="#d62728",
                           legend_label="end-effector")  # fmt: skip
        self.residual.x_range = Range1d(0.0, 1.0)
        self.residual.add_layout(
            Span(location=0.0, dimension="width", line_color="black", line_dash="dotted")
        )
        for plot in (self.position, self.residual):
            plot.legend.location = "top_right" if plot is self.residual else "bottom_right"
            plot.legend.click_policy = "hide"

    def _layout(self):
        controls = pn.Column(
            "### Controller", self.kp, self.kd, self.ki, self.convention,
            "### Shaper", self.shaper, self.tau, self.frequency, self.damping,
            "### Move", self.distance, self.velocity, self.acceleration, self.jerk,
            "### Plant and co-simulation", self.plant, self.step, self.algorithm,
            "### Downloads", self.download_scenario, self.download_csv,
            width=260,
        )  # fmt: skip
        views = pn.Column(
            self.message, self.status, pn.Row(self.metrics, self.loop),
            pn.pane.Bokeh(self.position), pn.pane.Bokeh(self.residual),
            pn.pane.Bokeh(self.error), pn.pane.Bokeh(self.torque), sizing_mode="stretch_width",
        )  # fmt: skip
        return pn.Row(controls, views, sizing_mode="stretch_width")

    # --- runs ----------------------------------------------------------------------------------

    def changed(self):
        """A control changed: ask for a run of the settings now on the page (superseding older ones)."""
        with self._lock:
            self._wanted = generation = next(self._generation)
        self.status.object = "running..."
        document = pn.state.curdoc
        self._worker.submit(self._run, generation, document)

    def _run(self, generation: int, document):
        with self._lock:
            if generation != self._wanted:
                return  # a later change is queued: this one is superseded
        settings = self.read_settings()
        try:
            if self.baseline is None or self._differs_in_base(settings):
                self.baseline = self._evaluator.evaluate(settings.baseline())
            evaluation = self._evaluator.evaluate(settings)
            error = None
        except SimulationError as refusal:  # the FMU said why: its logged errors, else the status
            said = [line.removeprefix("[Error] ") for line in refusal.log if line.startswith("[Error]")]
            evaluation, error = None, "; ".join(said) or str(refusal)
        except RobotrackError as refusal:
            evaluation, error = None, str(refusal)
        except Exception as failure:  # a defect: shown, never silent
            evaluation, error = None, f"{type(failure).__name__}: {failure}"
        with self._lock:
            if generation != self._wanted:
                return
        if document is not None:
            document.add_next_tick_callback(lambda: self._show(evaluation, error))
        else:
            self._show(evaluation, error)

    def _differs_in_base(self, settings: Settings) -> bool:
        base = self.baseline.settings
        keys = ("distance", "max_velocity", "max_acceleration", "max_jerk", "plant", "step_size", "algorithm")
        return any(getattr(base, k) != getattr(settings, k) for k in keys)

    def _show(self, evaluation: Evaluation | None, error: str | None):
        if error is not None:
            self.message.object = f"**Refused, the last good result stays on screen:** {error}"
            self.message.visible = True
            self.status.object = "refused"
            return
        self.message.visible = False
        self.last = evaluation
        self.settings = evaluation.settings
        self._plot(evaluation)
        self.metrics.object = self._metrics_table(evaluation)
        self.loop.object = self._loop_table(evaluation)
        self.status.object = (
            f"updated in {evaluation.elapsed * 1e3:.0f} ms ({evaluation.result.rows.size} rows)"
        )

    def _plot(self, evaluation: Evaluation):
        result, metrics = evaluation.result, evaluation.metrics
        t = result.time
        travel = result.parameters["servo"]["travel_per_count"]
        move = result.parameters["trajectory"]
        target = move["start_position"] + move["distance"]
        measured = measured_position(result)
        self.sources["command"].data = {"t": t, "y": result["trajectory.position"] / INCH}
        self.sources["measured"].data = {"t": t, "y": measured / INCH}
        effector = (
            result["plant.end_effector_position"] if "plant.end_effector_position" in result.columns else None
        )
        self.sources["effector"].data = {
            "t": t if effector is not None else [],
            "y": [] if effector is None else effector / INCH,
        }
        self.sources["error"].data = {"t": t, "y": result["servo.error_counts"] * travel * MM}
        self.sources["torque"].data = {"t": t, "y": result["servo.torque"]}
        self.sources["residual"].data = _after(t, measured, target, metrics.completion_time)
        self.sources["residual_effector"].data = (
            _after(t, effector, target, metrics.completion_time)
            if effector is not None
            else {"t": [], "y": []}
        )
        if self.baseline is not None:
            base = self.baseline
            base_measured = measured_position(base.result)
            self.sources["baseline_measured"].data = {"t": base.result.time, "y": base_measured / INCH}
            self.sources["baseline_residual"].data = _after(
                base.result.time, base_measured, target, base.metrics.completion_time
            )

    def _metrics_table(self, evaluation: Evaluation) -> str:
        m, b = evaluation.metrics, self.baseline.metrics if self.baseline else None
        lead = "end-effector" if evaluation.end_effector_vibration is not None else "encoder"
        rows = [
            ("commanded motion time", m.motion_time, b and b.motion_time, "s", 1.0, 3),
            (f"residual vibration ({lead})", evaluation.vibration, self.baseline and self.baseline.vibration,
             "mm", MM, 4),
            ("settling time (encoder)", m.settling_time, b and b.settling_time, "s", 1.0, 3),
            ("final error (encoder)", m.final_error, b and b.final_error, "mm", MM, 4),
        ]  # fmt: skip
        if evaluation.end_effector_vibration is not None:
            rows.append(
                (
                    "residual vibration (encoder)",
                    m.residual_vibration,
                    b and b.residual_vibration,
                    "mm",
                    MM,
                    4,
                )
            )
        cells = "".join(
            f'<tr class="metric-{i}"><td>{name}</td><td class="value">{_fmt(value, unit, scale, digits)}</td>'
            f"<td>{_fmt(base, unit, scale, digits)}</td>"
            f"<td>{_change(value, base, unit, scale, relative=not name.startswith('final error'))}</td></tr>"
            for i, (name, value, base, unit, scale, digits) in enumerate(rows)
        )
        return (
            "<table class='metrics-table'><tr><th>metric (SPEC section 5)</th><th>now</th>"
            f"<th>baseline: paper's original gains, no shaping</th><th>change</th></tr>{cells}</table>"
        )

    def _loop_table(self, evaluation: Evaluation) -> str:
        poles = evaluation.poles
        marker = "below" if poles.damping_ratio < 0.707 else "above"
        return (
            "<div class='loop-table'><b>The closed loop (python-control, sampled at T):</b><br>"
            f"dominant pair: damping ratio <span class='damping'>{poles.damping_ratio:.3f}</span>, "
            f"natural frequency {poles.natural_frequency:.1f} rad/s ({marker} the paper's 0.707)<br>"
            f"paper's root cause: about 0.16 with the original gains</div>"
        )

    # --- downloads -----------------------------------------------------------------------------

    def _scenario_file(self):
        return io.BytesIO(scenario_toml(self.settings).encode())

    def _csv_file(self):
        text = "" if self.last is None else csv_text(self.last.result.rows)
        return io.BytesIO(text.encode())

    def close(self):
        """The tab is gone: drop its queued runs, and free its FMUs once the current one ends
        (on a thread of its own: the server's event loop does not wait for a run)."""
        self._worker.shutdown(wait=False, cancel_futures=True)

        def finish():
            self._worker.shutdown(wait=True)
            self._evaluator.close()

        threading.Thread(target=finish, name="robotrack-tune-close", daemon=True).start()


def _inches(value: float) -> float:
    return value * INCH


def _after(time, position, target, completion):
    if completion is None:
        return {"t": [], "y": []}
    after = np.asarray(time) >= completion
    return {"t": np.asarray(time)[after] - completion, "y": (np.asarray(position)[after] - target) * MM}


def create_page(initial: Settings | None = None, native: bool = False):
    """One session's page (Panel calls this for every browser tab; ``native``: its runs on the
    built-in models' native C twins)."""
    page = Page(initial or Settings(), native=native)
    pn.state.on_session_destroyed(lambda context: page.close())
    # the first run once the tab is connected: a result that comes back before the session is
    # live would be handed to a document that never runs its next-tick callbacks
    pn.state.onload(page.changed)
    return page.layout
