"""The Viser control panels, built from the terms' declared parameters: no app code per term.

Each term gets a folder; each :class:`solver.params.Parameter` becomes a checkbox, a
dropdown or a slider (log-scaled where the parameter says so). A control changes the
session only through :meth:`app.session.Session.patch_params`, so the panels, the API and
scenario validation share one set of rules. The *Person* folder holds the person's body
switch, the walk, the built-in clips (played from where the person stands, fed through the
person's estimate as a tracker's data would be: :meth:`app.session.Session.play_clip`), and
speed and separation monitoring's section (``ssm``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import viser

from app.session import LOOP_MODES, Session
from solver import scenario
from solver.errors import CobotError
from solver.params import Parameter
from solver.recording import CLIPS
from solver.terms import TERM_CLASSES, SpeedSeparation

LOG_STEP = 0.1  # slider step in decades
MAX_DEVIATION = (0.0, 0.5)  # [m] range of the max-deviation slider (docs/method.md §5: δ⁺ = e_max / T)
EDIT_HOLD = 1.0  # [s] a control changed this recently is left alone by the refresh: the change is being applied


def settled(handle) -> bool:
    """Whether ``handle`` may show the session's value: it has not just changed, by the user
    (whose change reaches the session from Viser's thread pool) or by a refresh."""
    return time.time() - handle.update_timestamp >= EDIT_HOLD


class LogScale:
    """Maps a slider in decades to a parameter value; the slider's left end is 0 if 0 is allowed."""

    def __init__(self, parameter: Parameter):
        self.zero = parameter.low == 0
        low, high = parameter.slider or (parameter.low or 1.0, parameter.high)
        self.low, self.high = math.floor(math.log10(low)), math.ceil(math.log10(high))

    def value(self, decades: float) -> float:
        if self.zero and decades <= self.low:
            return 0.0
        return 10.0**decades

    def decades(self, value: float) -> float:
        if value <= 0:
            return self.low
        return min(max(math.log10(value), self.low), self.high)


class Control:
    """One GUI input bound to one parameter (or to the max deviation, which maps to ``bound``)."""

    def __init__(self, handle, to_param: Callable[[Any], Any], from_param: Callable[[Any], Any]):
        self.handle, self.to_param, self.from_param = handle, to_param, from_param

    def show(self, value: Any) -> None:
        shown = self.from_param(value)
        if self.handle.value != shown and settled(self.handle):
            self.handle.value = shown


class Panels:
    """Every control of the tuning app's side panel.

    Args:
        server: the Viser server.
        session: the live session the controls act on.
        scenario_names: the shipped scenarios for the picker.
        on_goal_mode: called with True/False when the user toggles goal mode.
        on_load: called after a scenario was loaded (the viewer rebuilds the scene).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        session: Session,
        scenario_names: list[str],
        on_goal_mode: Callable[[bool], None],
        on_load: Callable[[], None],
        on_add_obstacle: Callable[[str], None],
        on_remove_obstacle: Callable[[], None],
    ):
        self.session = session
        self.gui = server.gui
        self.controls: dict[tuple[str, str], Control] = {}
        self.error: str | None = None  # the last rejected edit, shown until the next good one
        with self.gui.add_folder("Run"):
            row = self.gui.add_button_group("Control", ("Play", "Pause", "Step", "Reset"))
            row.on_click(lambda event: self.act(lambda: session.control(event.target.value.lower())))
            self.scenario = self.gui.add_dropdown(
                "Scenario",
                tuple(scenario_names),
                initial_value=session.scenario.name if session.scenario.name in scenario_names else scenario_names[0],
            )
            self.scenario.on_update(lambda _: self._load(on_load))
            self.loop_mode = self.gui.add_dropdown("Loop mode", LOOP_MODES, initial_value=session.loop_mode)
            self.loop_mode.on_update(lambda _: self.act(lambda: session.set_loop_mode(self.loop_mode.value)))
            self.goal_mode = self.gui.add_checkbox("Goal mode (drag the target)", False)
            self.goal_mode.on_update(lambda _: on_goal_mode(self.goal_mode.value))
            self.physics = self.gui.add_checkbox(
                "Simulated arm (MuJoCo)",
                session.plant_state()["kind"] == "mujoco",
                hint="the commands drive an arm with mass, servos and contacts; the commanded arm shows as a ghost",
            )
            self.physics.on_update(
                lambda _: self.act(lambda: session.set_plant("mujoco" if self.physics.value else "kinematic"))
            )
            obstacles = self.gui.add_button_group("Obstacles", ("Add sphere", "Add box", "Remove last"))
            obstacles.on_click(
                lambda event: self.act(
                    on_remove_obstacle
                    if event.target.value == "Remove last"
                    else lambda: on_add_obstacle(event.target.value.split()[-1])
                )
            )
            self.status = self.gui.add_markdown("")
        with self.gui.add_folder("Person"):
            self.body = self.gui.add_checkbox(
                "body", "body" in session.human_pose(), hint="the person as capsules; off: the head sphere only"
            )
            self.body.on_update(lambda _: self.act(lambda: session.set_body(self.body.value)))
            walk = self.gui.add_button("Walk toward the robot", hint="walks up to the hand, stops, walks back")
            walk.on_click(lambda _: self.act(session.walk_toward_robot))
            self.clip = self.gui.add_dropdown(
                "Recording", tuple(CLIPS), initial_value="mocap:walk", hint="a built-in motion-capture clip"
            )
            play = self.gui.add_button_group("Clip", ("Play", "Stop"))
            play.on_click(
                lambda event: self.act(
                    (lambda: session.play_clip(self.clip.value)) if event.target.value == "Play" else session.stop_clip
                )
            )
            self.gui.add_markdown(f"<small>**ssm**: {SpeedSeparation.doc}</small>")
            for parameter in SpeedSeparation.parameters:
                label = "speed and separation monitoring" if parameter.name == "enabled" else None
                self._add_control(SpeedSeparation.section, parameter, label)
        for term_class in (c for c in TERM_CLASSES if c is not SpeedSeparation):
            title = term_class.section.replace("_", " ").capitalize() or "Tracking"
            with self.gui.add_folder(title, expand_by_default=term_class.section in ("manipulability", "human")):
                self.gui.add_markdown(f"<small>{term_class.doc}</small>")
                for parameter in term_class.parameters:
                    self._add_control(term_class.section, parameter)

    def _add_control(self, section: str, parameter: Parameter, label: str | None = None) -> None:
        value = self._current(section, parameter.name)
        label = label or parameter.name
        if parameter.kind == "bool":
            handle = self.gui.add_checkbox(label, value, hint=parameter.doc)
            control = Control(handle, bool, bool)
        elif parameter.kind == "choice":
            options = tuple(str(c) for c in parameter.choices)
            handle = self.gui.add_dropdown(label, options, initial_value=str(value), hint=parameter.doc)
            by_text = {str(c): c for c in parameter.choices}
            control = Control(handle, by_text.__getitem__, str)
        elif parameter.kind == "vector":  # the slack bound, offered as the deviation in metres
            dt = self.session.dt
            handle = self.gui.add_slider(
                "max deviation [m]",
                *MAX_DEVIATION,
                0.005,
                min(value[0] * dt, 0.5),
                hint="largest deviation from the path T·δ⁺ (sets every row of δ⁺)",
            )
            control = Control(
                handle,
                lambda e: [e / self.session.dt] * parameter.length,
                lambda bound: round(min(bound[0] * self.session.dt, MAX_DEVIATION[1]), 3),
            )
        elif parameter.log:
            scale = LogScale(parameter)
            handle = self.gui.add_slider(
                f"{label} (log₁₀)", scale.low, scale.high, LOG_STEP, round(scale.decades(value), 1), hint=parameter.doc
            )
            control = Control(handle, scale.value, lambda v: round(scale.decades(v), 1))
        else:
            low, high = parameter.slider or (parameter.low, parameter.high)
            step = (high - low) / 200
            handle = self.gui.add_slider(label, low, high, step, min(max(value, low), high), hint=parameter.doc)
            control = Control(handle, float, float)
        self.controls[(section, parameter.name)] = control
        handle.on_update(lambda _: self._changed(section, parameter.name))

    def _current(self, section: str, name: str) -> Any:
        params = self.session.params()
        return params[section][name] if section else params[name]

    def _changed(self, section: str, name: str) -> None:
        control = self.controls[(section, name)]
        value = control.to_param(control.handle.value)
        current = self._current(section, name)
        if control.from_param(current) == control.handle.value:
            return  # the GUI is only showing what the session has
        update = {section: {name: value}} if section else {name: value}
        self.act(lambda: self.session.patch_params(update))

    def act(self, action: Callable[[], Any]) -> None:
        try:
            action()
            self.error = None
        except CobotError as error:  # shown in the status readout; the session did not change
            self.error = str(error)

    def _load(self, on_load: Callable[[], None]) -> None:
        if self.scenario.value == self.session.scenario.name:
            return
        self.act(lambda: self.session.load(scenario.read(self.scenario.value)))
        on_load()

    def refresh(self, loop_stats: dict[str, float]) -> None:
        """Shows the session's parameters, status and loop rate (~10 Hz, from the viewer)."""
        params = self.session.params()
        for (section, name), control in self.controls.items():
            control.show(params[section][name] if section else params[name])
        if self.body.value != ("body" in self.session.human_pose()) and settled(self.body):
            self.body.value = not self.body.value
        state = self.session.state()
        plant = state["plant"]
        if self.physics.value != (plant["kind"] == "mujoco") and settled(self.physics):
            self.physics.value = not self.physics.value
        if self.scenario.value != state["scenario"] and state["scenario"] in self.scenario.options:
            self.scenario.value = state["scenario"]
        text = (  # two lines that do not wrap, so that the controls below never jump
            f"**status** `{state['status']}` · **{'playing' if state['running'] else 'paused'}**  \n"
            f"period {state['solve_time_us']:.0f} µs · loop {loop_stats['loop_hz']:.0f} Hz"
        )
        if plant["kind"] == "mujoco":
            touched = f" on `{plant['contact_with']}`" if plant["contact_with"] else ""
            text += f"  \ncontact {plant['contact_force']:.0f} N{touched}"
            if plant["contact_limit_exceeded"]:
                text += f" · **above ISO/TS 15066's {plant['contact_limit']:.0f} N**"
        if self.error:
            text += f"\n\n⚠ {self.error}"
        self.status.content = text
