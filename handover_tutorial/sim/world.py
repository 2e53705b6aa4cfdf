"""One PyBullet physics server with the project's fixed settings (chapter 1, "PyBullet and the iiwa").

Settings, and why:

- physics at 600 Hz: ``TIME_STEP`` = 1/200 s is one control period, split into ``SUBSTEPS`` = 3 physics steps
  of 1/600 s. The iiwa's own impedance loop runs at 1 kHz; at 600 Hz the friction grasp of the 1.5 kg bottle
  holds still for seconds (tests/test_world.py: no slip within 0.5 mm in a 5 s hold), and 240-500 Hz held
  too. The control law runs once per period and its torques are held over the three substeps: every loop it
  closes (arm impedance below 5 Hz with the initial policy and below 6.4 Hz at the stiffest safe settings,
  finger drive 9 Hz, the person's arm 3 Hz) keeps ω·dt below 0.3 for a 5 ms hold, a margin we keep well short
  of where a held control law goes unstable (the finger drive comes closest, at 0.27; the stiffest arm is at
  0.20; a 20 ms period does blow up, see tests/test_episode.py). The Python control law costs a little less than
  the three physics steps of a period, so the physics is about half of the wall time, and an episode runs
  several times faster than real time, depending on the machine and its load (bench/episode.py measures both;
  README "Speed").
- 50 solver iterations (``SOLVER_ITERATIONS``): with fewer, the grasp's slip force was no cheaper to compute
  and drifted; with more nothing changed.
- deterministic: one client per World, fixed settings, no real-time simulation, no randomness inside the
  physics; two worlds built the same way and stepped the same way give bit-identical states.

``World`` is a context manager: the client is always disconnected, also after an exception.
"""

from __future__ import annotations

import os
import sys
import time

from .bullet import check_joint_reaction_forces, import_pybullet, pybullet_data_path, stdout_to_stderr, urdf_path

p = import_pybullet()

TIME_STEP = 1.0 / 200.0  # s, one control period
SUBSTEPS = 3  # physics steps per control period (600 Hz physics)
SOLVER_ITERATIONS = 50
GRAVITY = 9.81  # m/s², along -z of the world


def check_display() -> None:
    """Refuse a PyBullet window where there is no screen to open it on.

    On Linux PyBullet's window needs an X display. Without one (a headless server, a remote Jupyter kernel)
    ``p.connect(p.GUI)`` ends the whole process, a notebook's kernel included, instead of raising; so ask
    first: RuntimeError when ``DISPLAY`` is not set, or when it names a display that takes no client (an X
    server that has gone, a forwarded display whose connection closed), asked through Xlib's ``XOpenDisplay``
    as PyBullet's window would. Other systems open their window without X.
    """
    if not sys.platform.startswith("linux"):
        return
    display = os.environ.get("DISPLAY")
    if not display:
        raise RuntimeError(
            "gui=True needs a display, and DISPLAY is not set (a machine without a screen, or a remote "
            "kernel): run without the window (gui=False) and look at rendered frames or a GIF replay instead"
        )
    if x_display_opens(display) is False:
        raise RuntimeError(
            f"gui=True needs a display, and DISPLAY={display} takes no window (no X server answers there): "
            "start one, or run without the window (gui=False) and look at rendered frames or a GIF replay instead"
        )


def x_display_opens(display: str) -> bool | None:
    """Whether the X display ``display`` (say ":0") accepts a client, asked with Xlib's ``XOpenDisplay``; None
    when Xlib cannot be loaded, so that nothing is refused on a guess."""
    import ctypes
    import ctypes.util

    library = ctypes.util.find_library("X11")
    if library is None:
        return None
    try:
        x11 = ctypes.CDLL(library)
    except OSError:
        return None
    x11.XOpenDisplay.restype = ctypes.c_void_p
    x11.XOpenDisplay.argtypes = [ctypes.c_char_p]
    x11.XCloseDisplay.argtypes = [ctypes.c_void_p]
    connection = x11.XOpenDisplay(display.encode())
    if not connection:
        return False
    x11.XCloseDisplay(connection)
    return True


class World:
    """A PyBullet client (``p.DIRECT``, or ``p.GUI`` with ``gui=True``) with gravity and the fixed settings.

    ``world.client`` is the physics client id to pass to every PyBullet call; ``world.t`` the simulated time
    in s, advanced by :meth:`step` by one control period ``time_step`` (s) of ``substeps`` physics steps.
    """

    def __init__(
        self,
        gui: bool = False,
        time_step: float = TIME_STEP,
        substeps: int = SUBSTEPS,
        solver_iterations: int = SOLVER_ITERATIONS,
    ):
        if not 1e-4 <= time_step <= 0.02:
            raise ValueError(f"time_step = {time_step} s is outside the allowed range [1e-4, 0.02] s")
        if int(substeps) != substeps or not 1 <= substeps <= 20:
            raise ValueError(f"substeps = {substeps} is outside the allowed range 1..20 (an integer)")
        if not 1 <= int(solver_iterations) <= 1000:
            raise ValueError(
                f"solver_iterations = {solver_iterations} is outside the allowed range [1, 1000]"
            )
        self.gui = bool(gui)
        self.time_step = float(time_step)
        self.substeps = int(substeps)
        self.solver_iterations = int(solver_iterations)
        self.client = -1
        self.t = 0.0
        self.n_steps = 0
        self._wall_start: float | None = None

    def __enter__(self) -> World:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def open(self) -> None:
        """Connect and apply the settings; a second call is an error."""
        if self.client >= 0:
            raise RuntimeError("this World is already open")
        if self.gui:
            check_display()
        check_joint_reaction_forces()  # once per process: a PyBullet whose wrist sensor would read wrong stops here
        with stdout_to_stderr():
            self.client = p.connect(p.GUI if self.gui else p.DIRECT)
        if self.client < 0:
            raise RuntimeError("could not connect to a PyBullet physics server")
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, -GRAVITY, physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.time_step,
            numSolverIterations=self.solver_iterations,
            numSubSteps=self.substeps,
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        p.setRealTimeSimulation(0, physicsClientId=c)
        p.setAdditionalSearchPath(str(pybullet_data_path()), physicsClientId=c)
        if self.gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=c)

    def close(self) -> None:
        """Disconnect (idempotent)."""
        if self.client >= 0:
            try:
                p.disconnect(physicsClientId=self.client)
            finally:
                self.client = -1

    @property
    def is_open(self) -> bool:
        return self.client >= 0 and p.isConnected(physicsClientId=self.client)

    def load_urdf(
        self, name: str, pos=(0.0, 0.0, 0.0), orn=(0.0, 0.0, 0.0, 1.0), fixed: bool = False, flags: int = 0
    ) -> int:
        """Load one of the project's URDFs (see :func:`urdf_path`) and return its body id."""
        with stdout_to_stderr():
            return p.loadURDF(
                str(urdf_path(name)),
                basePosition=pos,
                baseOrientation=orn,
                useFixedBase=fixed,
                flags=flags,
                physicsClientId=self.client,
            )

    @property
    def physics_rate(self) -> float:
        """Physics steps per second (Hz)."""
        return self.substeps / self.time_step

    def step(self) -> None:
        """Advance the physics by one control period (``substeps`` physics steps).

        With the GUI, waits so that the simulation runs no faster than real time (an episode is over in a
        fraction of a second otherwise); without it, runs as fast as it can.
        """
        p.stepSimulation(physicsClientId=self.client)
        self.n_steps += 1
        self.t = self.n_steps * self.time_step
        if self.gui:
            if self._wall_start is None:
                self._wall_start = time.perf_counter() - self.t
            ahead = self.t - (time.perf_counter() - self._wall_start)
            if ahead > 0:
                time.sleep(ahead)
