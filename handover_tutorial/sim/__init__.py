"""Part I: the simulated robot-to-human handover in PyBullet."""
