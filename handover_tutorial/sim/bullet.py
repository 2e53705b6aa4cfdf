"""Importing PyBullet without touching stdout, checking it, and finding the URDFs (chapter 1, "PyBullet and the
iiwa").

PyBullet's C core greets with "pybullet build time: ..." on import, and some builds print it with C ``printf``
to file descriptor 1. The command line prints JSON on stdout, so every module of :mod:`handover_tutorial.sim`
imports PyBullet through :func:`import_pybullet`, which points fd 1 at fd 2 for the duration of the import.
:func:`check_joint_reaction_forces` refuses a build whose joints report their reaction forces wrong, which the
wrist sensor would inherit.
"""

from __future__ import annotations

import importlib
import os
import sys
from contextlib import contextmanager
from functools import cache
from importlib import resources
from pathlib import Path


@contextmanager
def _pointed_at(target: int, *descriptors: int):
    """Point the file descriptors at ``target`` while the block runs (C printf included), then restore them.

    Where they cannot be saved (no real fd 1 in some notebook front ends) the block runs with them as they are.
    """
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = [os.dup(fd) for fd in descriptors]
    except (OSError, ValueError):
        yield
        return
    try:
        for fd in descriptors:
            os.dup2(target, fd)
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        for fd, original in zip(descriptors, saved, strict=True):
            os.dup2(original, fd)
            os.close(original)


def stdout_to_stderr():
    """Send everything written to file descriptor 1 (C printf included) to fd 2 while the block runs."""
    return _pointed_at(2, 1)


@cache
def import_pybullet():
    """The ``pybullet`` module, imported with its banner kept off stdout."""
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    with stdout_to_stderr():
        return importlib.import_module("pybullet")


def import_pybullet_quietly():
    """The ``pybullet`` module, imported with its banner silenced (stdout and stderr both).

    For worker processes: a pool of N workers would otherwise greet N times, in a notebook's cell or under the
    command line's progress bar, after the parent process has done so once. Where the descriptors cannot be
    redirected, the banner goes to stderr as with :func:`import_pybullet`.
    """
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    with silenced():
        return import_pybullet()


@contextmanager
def silenced():
    """Send file descriptors 1 and 2 (C printf included) to the null device while the block runs.

    For PyBullet calls whose chatter nobody should see: a worker's import, or a graded check, where one line on
    stderr would cost the cell its points. Errors still raise as exceptions.
    """
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        with _pointed_at(devnull, 1, 2):
            yield
    finally:
        os.close(devnull)


class FaultyPyBullet(RuntimeError):
    """The installed PyBullet computes what the simulation relies on wrong (:func:`check_joint_reaction_forces`)."""


#: The check of :func:`check_joint_reaction_forces`: a payload (kg) at a lever (m) from a horizontal hinge.
CHECK_PAYLOAD, CHECK_LEVER = 1.5, 0.1
#: The relative error of the weighed payload that the check allows.
CHECK_TOLERANCE = 0.01


def weigh_a_held_payload() -> tuple[float, float]:
    """The force PyBullet reports at a fixed joint that carries a payload, and the payload's weight (N).

    A hinge about x, driven by torque control with its velocity motor off (as the iiwa's joints are), holds a
    link still; the payload sits on that link through a fixed joint with a force/torque sensor, ``CHECK_LEVER``
    out along y. The hinge's torque is exactly the payload's moment, so nothing moves, and the sensor must read
    the payload's weight.
    """
    p = import_pybullet()
    g = 9.81
    with stdout_to_stderr():
        client = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -g, physicsClientId=client)
        box = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.02] * 3, physicsClientId=client)
        body = p.createMultiBody(
            baseMass=0, basePosition=[0, 0, 1], linkMasses=[1.0, CHECK_PAYLOAD],
            linkCollisionShapeIndices=[box, box], linkVisualShapeIndices=[-1, -1],
            linkPositions=[[0, 0, 0], [0, CHECK_LEVER, 0]], linkOrientations=[[0, 0, 0, 1]] * 2,
            linkInertialFramePositions=[[0, 0, 0]] * 2, linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2,
            linkParentIndices=[0, 1], linkJointTypes=[p.JOINT_REVOLUTE, p.JOINT_FIXED],
            linkJointAxis=[[1, 0, 0], [0, 0, 1]], physicsClientId=client)
        p.setJointMotorControl2(body, 0, p.VELOCITY_CONTROL, force=0, physicsClientId=client)
        p.enableJointForceTorqueSensor(body, 1, True, physicsClientId=client)
        for _ in range(10):
            p.setJointMotorControl2(body, 0, p.TORQUE_CONTROL, force=CHECK_PAYLOAD * g * CHECK_LEVER,
                                    physicsClientId=client)
            p.stepSimulation(physicsClientId=client)
        fx, fy, fz = p.getJointState(body, 1, physicsClientId=client)[2][:3]
    finally:
        p.disconnect(physicsClientId=client)
    return float((fx * fx + fy * fy + fz * fz) ** 0.5), CHECK_PAYLOAD * g


@cache
def check_joint_reaction_forces() -> None:
    """Refuse a PyBullet whose joints report their reaction forces wrong (once per process, about 20 ms).

    PyBullet 3.2.6 and older add a torque-controlled joint's motor torque into the reaction of the joints after
    it (fixed in 3.2.7 by bullet3 pull request 4583): the check's payload then weighs about twice its weight.
    The wrist sensor is such a reading, and the finger law, the release and every metric rest on it, so with
    such a build every handover would be wrong. :class:`~handover_tutorial.sim.world.World` calls this before
    its first client connects. Raises :class:`FaultyPyBullet` naming the build and what to install.
    """
    reading, weight = weigh_a_held_payload()
    if not abs(reading - weight) <= CHECK_TOLERANCE * weight:
        try:
            from importlib.metadata import version

            build = f"pybullet {version('pybullet')}"
        except Exception:  # a build without package metadata
            build = "this pybullet"
        raise FaultyPyBullet(
            f"{build} reports joint reaction forces wrong: a {CHECK_PAYLOAD} kg payload held still weighed "
            f"{reading:.2f} N instead of {weight:.2f} N. The simulated wrist sensor, the finger law and every "
            "handover rest on that reading. Install pybullet 3.2.7 or newer from PyPI "
            "(pip install 'pybullet>=3.2.7'); conda-forge's and the Linux distributions' pybullet 3.25 is built "
            "from a Bullet that predates the fix.")


def pybullet_data_path() -> Path:
    """The folder of ``pybullet_data`` (where the iiwa's ``kuka_iiwa/model.urdf`` lives)."""
    import pybullet_data

    return Path(pybullet_data.getDataPath())


def urdf_path(name: str) -> Path:
    """The path of one of the project's URDFs, e.g. ``urdf_path("bottle.urdf")``.

    Looks in the installed package ``handover_tutorial.urdf`` first (a wheel carries ``urdf/`` there), then in
    ``urdf/`` at the top of the source tree. Raises ValueError for a name that is in neither.
    """
    known: set[str] = set()
    try:
        installed = resources.files("handover_tutorial.urdf")
        candidate = installed.joinpath(name)
        if candidate.is_file():
            return Path(str(candidate))
        known.update(p.name for p in installed.iterdir() if p.name.endswith(".urdf"))
    except (ModuleNotFoundError, TypeError):
        pass
    source = Path(__file__).resolve().parents[2] / "urdf"
    if (source / name).is_file():
        return source / name
    known.update(p.name for p in source.glob("*.urdf"))
    raise ValueError(f"no URDF named {name!r}; the project's URDFs are: "
                     f"{', '.join(sorted(known)) or '(none found: the package is installed without its urdf/ folder)'}")
