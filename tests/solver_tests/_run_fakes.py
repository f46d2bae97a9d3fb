"""Stand-ins for a stepper and a scene, for the run modules' tests (no particles, no numba)."""

from types import SimpleNamespace

import numpy as np

from solver.integrator import SimulationError


class FakeStepper:
    """Steps of ``dt`` (shortened to land on ``t_next``) over ``n`` fluid particles; raises
    SimulationError on step ``fail_at``; ``vmax`` as set."""

    def __init__(self, dt=0.02, n=4, fail_at=None, vmax=0.0):
        self.time, self.step_count, self.dt, self.fail_at = 0.0, 0, dt, fail_at
        self.ids = np.arange(n)
        self.kind = np.zeros(n, dtype=np.int8)
        self.vmax, self.amax, self.list_builds, self.scheme = vmax, 0.0, 0, "paper"
        self.kernel = SimpleNamespace(h=0.1)
        self.timers = SimpleNamespace(seconds={"forces": 0.5}, add=lambda name, s: None)
        self.rho = np.full(n, 1000.0)

    def step(self, t_next):
        if self.step_count == self.fail_at:
            raise SimulationError("blew up", self.step_count, self.time)
        dt = min(self.dt, t_next - self.time)
        self.time += dt
        self.step_count += 1
        return dt

    def counts(self):
        return {"total": self.ids.size, "fluid": self.ids.size, "boundary": 0}

    def refresh_density(self):
        pass

    def frame(self):
        """(ids, x, v, rho, p) in id order: particle i at (i, time), moving at (1, 0)."""
        n = self.ids.size
        x = np.stack([np.arange(n, dtype=float), np.full(n, self.time)], axis=1)
        v = np.tile([1.0, 0.0], (n, 1))
        return self.ids.copy(), x, v, self.rho.copy(), np.zeros(n)


class FakeOutput:
    """Records each write: (time, check)."""

    def __init__(self):
        self.writes = []

    def write(self, stepper, check=True):
        self.writes.append((round(stepper.time, 12), check))

    @property
    def frames_written(self):
        return len(self.writes)


def fake_scene(end_time=0.1, interval=0.05, max_steps=None, c_s=10.0, scheme="paper",
               max_density_deviation=0.25):
    """The parts of a scene the run loop and its checks read."""
    return SimpleNamespace(
        name="fake", end_time=end_time, output_interval=interval,
        fluid=SimpleNamespace(rho0=1000.0, c_s=c_s),
        numerics=SimpleNamespace(max_steps=max_steps, scheme=scheme,
                                 max_density_deviation=max_density_deviation))
