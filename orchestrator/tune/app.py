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
from .model import END_EFFECTOR, PLANTS, Evaluation, Evaluator, Settings, scenario_toml
from .units import DEFAULT_UNITS, MOVE_CONTROLS, UNIT_SYSTEMS, Unit, UnitSystem, per_time

#: the paper's values, marked beside the controls (the move's in SI, shown in the page's units)
PAPER_MARKS = {
    "kp": "paper: 320",
    "kd": "paper: 0.96 s, retuned 1.92 s",
    "ki": "paper: 1.5",
    "smoother_time_constant": "paper: 0.05 s",
}
PAPER_MOVE = {
    "distance": 17.5 * INCH,
    "max_velocity": 30.0 * INCH,
    "max_acceleration": 100.0 * INCH,
    "max_jerk": 20000.0 * INCH,
}
#: the move's controls' steps, in the page's move unit per time power
MOVE_STEPS = {"m": (0.01, 0.02, 0.25, 50.0), "in": (0.5, 1.0, 10.0, 1000.0)}
#: the gain conventions, said where the gains are entered (SPEC section 3)
CONVENTIONS = (
    "<b>galil</b>: u = 4 KP e + 4 (KD/T) (e<sub>k</sub> - e<sub>k-1</sub>) + (KI/2) &Sigma;e, KD in s "
    "(a Galil controller's KD register value is KD/T)<br><b>textbook</b>: u = KP e + (KD/T) (e<sub>k</sub> - "
    "e<sub>k-1</sub>) + KI T &Sigma;e<br>e in encoder counts, u in DAC counts, T the sample time"
)
WIDTH = 280  # px, of a control: its label and mark fit on one line


def _change(value, baseline, relative: bool = True, unit=None) -> str:
    """The change from the baseline: in % of it, or (a signed quantity) the difference in ``unit``."""
    if value is None or baseline is None:
        return ""
    if not relative:
        return f"{(value - baseline) / unit.scale:+.{unit.digits}f} {unit.symbol}"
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
        self._quiet = False  # the page itself is setting its controls (a switch of units): no run
        self._shown: dict[str, tuple[float, float]] = {}  # a move control: (the value shown, its SI value)
        self._build_widgets()
        self._build_plots()
        self.layout = self._layout()

    # --- controls ------------------------------------------------------------------------------

    @property
    def unit_system(self) -> UnitSystem:
        return UNIT_SYSTEMS[self.units.value]

    def _number(self, name: str, label: str, value: float, step: float, css: str):
        mark = PAPER_MARKS.get(name)
        widget = pn.widgets.FloatInput(
            name=f"{label} ({mark})" if mark else label,
            value=value,
            step=step,
            css_classes=[css],
            width=WIDTH,
        )
        widget.param.watch(lambda event: self.changed(), "value")
        return widget

    def _build_widgets(self):
        s = self.settings
        self.units = pn.widgets.RadioButtonGroup(
            name="units", options=list(UNIT_SYSTEMS), value=DEFAULT_UNITS, css_classes=["units-input"]
        )
        self.units.param.watch(self._units_changed, "value")
        self.kp = self._number("kp", "KP", s.kp, 10.0, "kp-input")
        self.kd = self._number("kd", "KD [s]", s.kd, 0.02, "kd-input")
        self.ki = self._number("ki", "KI", s.ki, 0.1, "ki-input")
        self.convention = pn.widgets.Select(
            name="gain convention", options=["galil", "textbook"], value=s.gain_convention,
            css_classes=["convention-input"], width=WIDTH,
        )  # fmt: skip
        self.convention_note = pn.pane.HTML(
            f"<small>{CONVENTIONS}</small>", css_classes=["convention-note"], width=WIDTH,
            styles={"white-space": "normal", "overflow-wrap": "anywhere"},
        )  # fmt: skip
        self.shaper = pn.widgets.Select(
            name="shaper", options=list(SHAPERS), value=s.shaper, css_classes=["shaper-input"], width=WIDTH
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
        self.move = {
            name: self._number(name, label, 0.0, 1.0, f"{name.removeprefix('max_')}-input")
            for name, label, _ in MOVE_CONTROLS
        }
        self.distance, self.velocity = self.move["distance"], self.move["max_velocity"]
        self.acceleration, self.jerk = self.move["max_acceleration"], self.move["max_jerk"]
        self._show_move(s)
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
            width=WIDTH,
        )
        for widget in (self.convention, self.shaper, self.plant, self.algorithm):
            widget.param.watch(lambda event: self.changed(), "value")
        self.message = pn.pane.Alert("", alert_type="danger", visible=False, css_classes=["refusal"])
        self.status = pn.pane.Markdown("", css_classes=["status"])
        self.metrics = pn.pane.HTML("", css_classes=["metrics"])
        self.loop = pn.pane.HTML("", css_classes=["loop"])
        self.download_scenario = pn.widgets.FileDownload(
            callback=self._scenario_file, filename="tuned.toml", label="scenario TOML (SI)",
            button_type="primary", css_classes=["download-scenario"],
        )  # fmt: skip
        self.download_csv = pn.widgets.FileDownload(
            callback=self._csv_file,
            filename="run.csv",
            label="last run's CSV (SI)",
            css_classes=["download-csv"],
        )

    def _show_move(self, settings: Settings) -> None:
        """The move's controls in the page's units: labels, marks, steps and values (no run)."""
        unit = self.unit_system.move
        quiet, self._quiet = self._quiet, True
        try:
            for (name, label, power), step in zip(MOVE_CONTROLS, MOVE_STEPS[unit.symbol], strict=True):
                widget, value = self.move[name], getattr(settings, name)
                symbol = per_time(unit.symbol, power)
                widget.name = f"{label} [{symbol}] (paper: {unit.shown(PAPER_MOVE[name]):g} {symbol})"
                widget.step = step
                shown = unit.shown(value)
                self._shown[name] = (shown, value)
                widget.value = shown
        finally:
            self._quiet = quiet

    def _move_value(self, name: str) -> float:
        """A move control's value in SI: the exact value it shows, if unchanged, else what it reads."""
        value = self.move[name].value
        shown, si = self._shown.get(name, (None, None))
        return si if value == shown else value * self.unit_system.move.scale

    def read_settings(self) -> Settings:
        return replace(
            self.settings,
            kp=self.kp.value, kd=self.kd.value, ki=self.ki.value, gain_convention=self.convention.value,
            shaper=self.shaper.value, smoother_time_constant=self.tau.value,
            shaper_frequency=self.frequency.value, shaper_damping=self.damping.value,
            distance=self._move_value("distance"), max_velocity=self._move_value("max_velocity"),
            max_acceleration=self._move_value("max_acceleration"), max_jerk=self._move_value("max_jerk"),
            plant=self.plant.value, step_size=self.step.value, algorithm=self.algorithm.value,
        )  # fmt: skip

    # --- plots ---------------------------------------------------------------------------------

    def _build_plots(self):
        self.sources = {
            key: ColumnDataSource({"t": [], "y": []})
            for key in ("command", "measured", "effector", "error", "error_effector", "torque", "residual",
                        "residual_effector", "baseline_measured", "baseline_effector", "baseline_residual",
                        "baseline_residual_effector")
        }  # fmt: skip

        def panel(title, name):
            plot = figure(title=title, name=name, height=250, sizing_mode="stretch_width",
                          x_axis_label="time [s]", tools="pan,box_zoom,wheel_zoom,reset,save")  # fmt: skip
            plot.toolbar.logo = None
            return plot

        def line(plot, key, colour, label, **style):
            return plot.line("t", "y", source=self.sources[key], color=colour, legend_label=label, **style)

        grey, pink = "#bbbbbb", "#f2b8b8"
        self.position = panel("Commanded vs measured position", "position-plot")
        line(self.position, "command", "black", "command", line_dash="dashed")
        line(self.position, "baseline_measured", grey, "baseline: encoder", line_width=3)
        baseline_effector = line(
            self.position, "baseline_effector", pink, "baseline: end-effector", line_width=3
        )
        line(self.position, "measured", "#1f77b4", "encoder")
        effector = line(self.position, "effector", "#d62728", "end-effector")
        self.error = panel("Following error (command - measured)", "error-plot")
        line(self.error, "error", "#1f77b4", "command - encoder")
        error_effector = line(self.error, "error_effector", "#d62728", "command - end-effector")
        self.torque = panel("Motor torque (servo output)", "torque-plot")
        self.torque.line("t", "y", source=self.sources["torque"], color="#2ca02c")
        self.residual = panel("Residual vibration after motion completion", "residual-plot")
        self.residual.xaxis.axis_label = "time after completion [s]"
        line(self.residual, "baseline_residual", grey, "baseline: encoder", line_width=3)
        baseline_residual = line(
            self.residual, "baseline_residual_effector", pink, "baseline: end-effector", line_width=3
        )
        line(self.residual, "residual", "#1f77b4", "encoder")
        residual = line(self.residual, "residual_effector", "#d62728", "end-effector")
        #: what only the compliant plant has, with its legend entries: hidden on the rigid plant
        self._effector_lines = [
            (self.position, baseline_effector), (self.position, effector), (self.error, error_effector),
            (self.residual, baseline_residual), (self.residual, residual),
        ]  # fmt: skip
        self.residual.x_range = Range1d(0.0, 1.0)
        self.residual.add_layout(
            Span(location=0.0, dimension="width", line_color="black", line_dash="dotted")
        )
        for plot in (self.position, self.residual, self.error):
            plot.legend.location = "bottom_right" if plot is self.position else "top_right"
            plot.legend.click_policy = "hide"
            plot.legend.background_fill_alpha = 0.6  # the traces show through
        self._label_axes()

    def _label_axes(self) -> None:
        units = self.unit_system
        self.position.yaxis.axis_label = f"track position [{units.position.symbol}]"
        self.error.yaxis.axis_label = f"error [{units.small.symbol}]"
        self.torque.yaxis.axis_label = f"torque [{units.torque.symbol}]"
        self.residual.yaxis.axis_label = f"position - target [{units.small.symbol}]"

    def _show_end_effector(self, shown: bool) -> None:
        """The end-effector's lines and their legend entries: on the compliant plant only."""
        for plot, renderer in self._effector_lines:
            renderer.visible = shown
            for item in plot.legend.items:
                if renderer in item.renderers:
                    item.visible = shown

    def _layout(self):
        controls = pn.Column(
            "### Units", self.units,
            "### Controller", self.kp, self.kd, self.ki, self.convention, self.convention_note,
            "### Shaper", self.shaper, self.tau, self.frequency, self.damping,
            "### Move", self.distance, self.velocity, self.acceleration, self.jerk,
            "### Plant and co-simulation", self.plant, self.step, self.algorithm,
            "### Downloads", self.download_scenario, self.download_csv,
            width=WIDTH + 20, css_classes=["controls"],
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
        if self._quiet:
            return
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

    def _units_changed(self, event) -> None:
        """Another system of units: the same settings and results, shown in it (no run)."""
        previous = UNIT_SYSTEMS[event.old]
        move = {name: self._shown.get(name, (None, None)) for name, _, _ in MOVE_CONTROLS}
        values = {
            name: si if self.move[name].value == shown else self.move[name].value * previous.move.scale
            for name, (shown, si) in move.items()
        }
        self._show_move(replace(self.settings, **values))
        self._label_axes()
        if self.last is not None:
            self._plot(self.last)
            self.metrics.object = self._metrics_table(self.last)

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
        units = self.unit_system
        result, metrics = evaluation.result, evaluation.metrics
        t = result.time
        travel = result.parameters["servo"]["travel_per_count"]
        move = result.parameters["trajectory"]
        target = move["start_position"] + move["distance"]
        command = result["trajectory.position"]
        measured = measured_position(result)
        effector = result[END_EFFECTOR] if END_EFFECTOR in result.columns else None
        nothing = {"t": [], "y": []}
        position, small = units.position.scale, units.small.scale
        self.sources["command"].data = {"t": t, "y": command / position}
        self.sources["measured"].data = {"t": t, "y": measured / position}
        self.sources["error"].data = {"t": t, "y": result["servo.error_counts"] * travel / small}
        self.sources["torque"].data = {"t": t, "y": result["servo.torque"] / units.torque.scale}
        self.sources["residual"].data = _after(t, measured, target, metrics.completion_time, small)
        if effector is None:
            for key in ("effector", "error_effector", "residual_effector"):
                self.sources[key].data = nothing
        else:
            self.sources["effector"].data = {"t": t, "y": effector / position}
            self.sources["error_effector"].data = {"t": t, "y": (command - effector) / small}
            self.sources["residual_effector"].data = _after(
                t, effector, target, metrics.completion_time, small
            )
        base = self.baseline
        if base is not None:
            base_t, base_measured = base.result.time, measured_position(base.result)
            completion = base.metrics.completion_time
            self.sources["baseline_measured"].data = {"t": base_t, "y": base_measured / position}
            self.sources["baseline_residual"].data = _after(base_t, base_measured, target, completion, small)
            base_effector = base.result[END_EFFECTOR] if END_EFFECTOR in base.result.columns else None
            if base_effector is None:
                self.sources["baseline_effector"].data = self.sources["baseline_residual_effector"].data = (
                    nothing
                )
            else:
                self.sources["baseline_effector"].data = {"t": base_t, "y": base_effector / position}
                self.sources["baseline_residual_effector"].data = _after(
                    base_t, base_effector, target, completion, small
                )
        self._show_end_effector(effector is not None)

    def _metrics_table(self, evaluation: Evaluation) -> str:
        units = self.unit_system
        m, b = evaluation.metrics, self.baseline.metrics if self.baseline else None
        e = evaluation.end_effector
        be = self.baseline.end_effector if self.baseline else None
        seconds = Unit("s", 1.0, 3)
        lead = "end-effector" if e is not None else "encoder"
        rows = [
            ("commanded motion time", m.motion_time, b and b.motion_time, seconds, True),
            (f"residual vibration ({lead})", evaluation.vibration, self.baseline and self.baseline.vibration,
             units.small, True),
        ]  # fmt: skip
        if e is not None:  # the end-effector's rows first, then the encoder's
            rows += [
                ("final error (end-effector)", e.final_error, be and be.final_error, units.small, False),
                ("residual vibration (encoder)", m.residual_vibration, b and b.residual_vibration,
                 units.small, True),
            ]  # fmt: skip
        rows += [
            ("settling time (encoder)", m.settling_time, b and b.settling_time, seconds, True),
            ("final error (encoder)", m.final_error, b and b.final_error, units.small, False),
        ]
        cells = "".join(
            f'<tr class="metric-{i}"><td>{name}</td><td class="value">{unit.text(value)}</td>'
            f"<td>{unit.text(base)}</td><td>{_change(value, base, relative, unit)}</td></tr>"
            for i, (name, value, base, unit, relative) in enumerate(rows)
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


def _after(time, position, target, completion, scale: float):
    """A measured position after the completion, against the target, in units of ``scale`` [m]."""
    if completion is None:
        return {"t": [], "y": []}
    after = np.asarray(time) >= completion
    return {"t": np.asarray(time)[after] - completion, "y": (np.asarray(position)[after] - target) / scale}


def create_page(initial: Settings | None = None, native: bool = False):
    """One session's page (Panel calls this for every browser tab; ``native``: its runs on the
    built-in models' native C twins)."""
    page = Page(initial or Settings(), native=native)
    pn.state.on_session_destroyed(lambda context: page.close())
    # the first run once the tab is connected: a result that comes back before the session is
    # live would be handed to a document that never runs its next-tick callbacks
    pn.state.onload(page.changed)
    return page.layout
