"""The interactive page of `ccik view`: the arm follows the target gizmo, or FK sliders drive it.

Modes (the GUI's "mode"):
  follow: the resolved-rate controller (ccik.ResolvedRateController) steps towards the gizmo at
      a fixed rate (`rate` [Hz], dt = 1/rate), within every limit;
  IK on release: solve_ik from the current lengths when the gizmo is let go;
  FK sliders: one slider per actuator [mm] (an inextensible section's other two lengths move
      to keep l1 + l2 + l3 = 3·L0).
The target is a position (the gizmo's origin) or a pose (its frame).
"""

from __future__ import annotations

import sys
import threading

import numpy as np

from ..control import ResolvedRateController
from ..ik import solve_ik
from ..model import MODEL_NAMES
from ..model import make_model

MODES = ("follow (controller)", "IK on release", "FK sliders")
TARGETS = ("position", "pose")
DEFAULT_RATE = 50.0  # [Hz]: controller steps per second in follow mode
MIN_RATE, MAX_RATE = 1.0, 1000.0  # [Hz]: the rates follow mode takes


def _straight(robot, q) -> bool:
    """True if every inextensible section's three lengths are equal (within 1e-12 m): the
    configuration at which the arc models of Jones and Walker–Frazelle are singular."""
    return all(np.ptp(q[3 * i:3 * i + 3]) <= 1e-12 for i in range(robot.n_sections))


class ViewApp:
    """GUI and behaviour on a Viewer; `close()` stops the controller thread (not the viewer)."""

    def __init__(self, viewer, rate: float = DEFAULT_RATE, model_options: dict | None = None):

        if not (isinstance(rate, (int, float)) and MIN_RATE <= rate <= MAX_RATE):
            raise ValueError(f"rate must be within {MIN_RATE:g}..{MAX_RATE:g} Hz, got {rate!r}")
        self.viewer = viewer
        self.rate = float(rate)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._syncing = False
        self._status_error = False
        self.model_options = dict(model_options or {})
        self.controller = ResolvedRateController(viewer.model, 1.0 / self.rate)
        gui = viewer.server.gui
        model = viewer.model

        with gui.add_folder("Control", order=0.0):
            self.mode = gui.add_dropdown("mode", MODES, initial_value=MODES[0])
            self.target_kind = gui.add_dropdown("target", TARGETS, initial_value=TARGETS[0])
            self.model_choice = gui.add_dropdown("model", MODEL_NAMES, initial_value=model.name)
            self.status = gui.add_markdown("drag the gizmo: the arm follows")
            reset = gui.add_button("reset: rest lengths, target at the tip")
        robot = model.robot
        b = robot.feasible_length_bounds
        self.sliders = []
        with gui.add_folder("Actuators (FK sliders) [mm]", order=5.0, expand_by_default=False):
            for j in range(robot.n_actuators):
                s = gui.add_slider(f"l{j + 1}", min=float(b[j, 0] * 1e3), max=float(b[j, 1] * 1e3), step=0.01,
                                   initial_value=float(viewer.q[j] * 1e3), disabled=True)
                s.on_update(lambda _e, j=j: self._slider_moved(j))
                self.sliders.append(s)

        @self.mode.on_update
        def _(_e):
            fk = self.mode.value == MODES[2]
            self._sync_sliders()
            for s in self.sliders:
                s.disabled = not fk
            self.status.content = {MODES[0]: "drag the gizmo: the arm follows",
                                   MODES[1]: "drag the gizmo and let go: IK solves",
                                   MODES[2]: "move the sliders"}[self.mode.value]

        @self.model_choice.on_update
        def _(_e):
            self._change_model(self.model_choice.value)

        @viewer.gizmo.on_update
        def _(event):
            if self.mode.value == MODES[1] and getattr(event, "phase", "end") == "end":  # let go
                self.solve_ik()

        @reset.on_click
        def _(_e):
            with self._lock:
                self.viewer.show(robot.rest_lengths)
                self.viewer.target = self.viewer.tip
                self._sync_sliders()

        self._thread = threading.Thread(target=self._follow, name="ccik-view-follow", daemon=True)
        self._thread.start()

    # --- behaviour ---------------------------------------------------------------------
    def reference(self):
        """The target as the controller and IK take it: a position (3,) or a pose (4, 4)."""
        T = self.viewer.target
        return T if self.target_kind.value == "pose" else T[:3, 3].copy()

    def step(self) -> bool:
        """One controller step towards the target; True if the arm moved."""
        with self._lock:
            q = self.viewer.q
            step = self.controller.step(q, self.reference())
            self._report(step.status)
            moved = bool(np.max(np.abs(step.q_next - q)) > 1e-12)
            if moved:
                self.viewer.show(step.q_next)
                if self.viewer.compared is not None:
                    self.viewer.show_compared(step.q_next)
            return moved

    def solve_ik(self):

        with self._lock:
            r = solve_ik(self.viewer.model, self.reference(), q0=self.viewer.q, time_limit=0.5)
            self.viewer.show(r.q)
            if self.viewer.compared is not None:
                self.viewer.show_compared(r.q)
            self.status.content = f"IK: {'reached' if r.success else 'closest point'}: {r.status}"
            return r

    def _report(self, status: str):
        """The page's status line for a controller step's status (changed only when it changes)."""
        if status == "model_error":
            model = self.viewer.model
            if _straight(model.robot, self.viewer.q) and getattr(model, "singular_model", False):
                # the way out: start bent by (+δ, 0, −δ), δ = 1e-3 of each section's rest length (sums kept)
                q = self.viewer.q.copy()
                for i, sec in enumerate(model.robot.sections):
                    q[3 * i] += 1e-3 * sec.rest_length
                    q[3 * i + 2] -= 1e-3 * sec.rest_length
                self.viewer.show(q)
                text = (f"{model.name} is singular at the straight start: the arm starts slightly bent "
                        f"(1e-3 of each section's length) to follow; allen or godage need no such start")
                self._status_error = False
                self.status.content = text
                return
            text = f"{model.name}: the model failed at these lengths (model_error); the arm holds"
        elif self._status_error:
            text = "drag the gizmo: the arm follows"
        else:
            return
        self._status_error = status == "model_error"
        if self.status.content != text:
            self.status.content = text

    def _follow(self):
        period = 1.0 / self.rate
        warned = False
        while not self._stop.wait(period):
            if self.mode.value != MODES[0]:
                continue
            try:
                self.step()
            except Exception as exc:  # never die: one line on stderr (once)
                if self.viewer.closed:  # the viewer closed under us
                    return
                if not warned:

                    print(f"ccik view: a controller step failed ({type(exc).__name__}: "
                          f"{' '.join(str(exc).split())}); still following", file=sys.stderr)
                    warned = True

    def _slider_moved(self, j: int):
        if self._syncing or self.mode.value != MODES[2]:
            return
        with self._lock:
            robot = self.viewer.model.robot
            q = self.viewer.q.copy()
            new = self.sliders[j].value * 1e-3
            i = j // 3
            b = robot.feasible_length_bounds
            if not robot.sections[i].extensible:
                # the other two take up the change equally (then clipped; the rest goes to the other)
                delta = new - q[j]
                others = [k for k in range(3 * i, 3 * i + 3) if k != j]
                q[j] = new
                for k in others:
                    q[k] -= delta / 2
                q[others] = np.clip(q[others], b[others, 0], b[others, 1])
                q[j] = 3 * robot.sections[i].rest_length - q[others].sum()
            else:
                q[j] = new
            q = np.clip(q, b[:, 0], b[:, 1])
            self.viewer.show(q)
            if self.viewer.compared is not None:
                self.viewer.show_compared(q)
            self._sync_sliders()

    def _sync_sliders(self):
        self._syncing = True
        try:
            for s, v in zip(self.sliders, self.viewer.q):
                if abs(s.value - v * 1e3) > 1e-9:
                    s.value = float(v * 1e3)
        finally:
            self._syncing = False

    def _change_model(self, name: str):

        self.status.content = f"building model {name}…"
        try:
            model = make_model(self.viewer.model.robot, name)
        except Exception as exc:  # shown in the page, one line
            self.status.content = f"model {name}: {' '.join(str(exc).split())}"
            return
        with self._lock:
            self.viewer.set_model(model)
            self.controller = ResolvedRateController(model, 1.0 / self.rate)
        self.status.content = f"model {name}"

    def close(self):
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
