"""open_ray: the one place FORGE connects to Ray, for candidates (RayExecutor) and for experiment
cells. Checked against a stand-in ``ray`` module, so no Ray instance starts: an unreachable cluster
is a FORGE error that says what to do, an existing connection is kept, and FORGE's SIGTERM handler
survives the handler ``ray.init`` installs."""

from __future__ import annotations

import signal

import pytest

from forge import stopping
from forge.execution import ray_executor
from forge.execution.ray_executor import RayExecutor, RayUnavailableError, open_ray
from forge.experiment import ExperimentSpec, ExperimentStore, run_experiment
from forge.stopping import stop_on_sigterm, stops_on_sigterm


class StandInRay:
    """Records ``init``; fails it with ``error`` (what Ray raises for an address nobody answers)."""

    def __init__(self, *, connected: bool = False, error: Exception | None = None) -> None:
        self.connected, self.error, self.inits = connected, error, []

    def is_initialized(self) -> bool:
        return self.connected

    def init(self, **kwargs) -> None:
        self.inits.append(kwargs)
        signal.signal(signal.SIGTERM, lambda signum, frame: None)  # Ray's driver handler replaces FORGE's
        if self.error is not None:
            raise self.error
        self.connected = True


@pytest.fixture
def stand_in(monkeypatch):
    def install(**kw) -> StandInRay:
        ray = StandInRay(**kw)
        monkeypatch.setattr(ray_executor, "_import_ray", lambda: ray)
        return ray
    before = signal.getsignal(signal.SIGTERM)
    yield install
    signal.signal(signal.SIGTERM, before)
    stopping._received.clear()


def test_an_unreachable_cluster_is_a_forge_error_that_says_what_to_do(stand_in):
    stand_in(error=ConnectionError("Could not connect to 10.0.0.9:6379"))
    with pytest.raises(RayUnavailableError) as caught:
        open_ray("10.0.0.9:6379", log_to_driver=False)
    message = str(caught.value)
    assert "10.0.0.9:6379" in message and "ray start --head" in message and "--ray-address" in message


def test_a_local_instance_is_started_and_owned(stand_in):
    ray = stand_in()
    module, owns = open_ray(None, log_to_driver=False, num_cpus=2)
    assert module is ray and owns
    assert ray.inits == [{"address": None, "include_dashboard": False, "log_to_driver": False, "num_cpus": 2}]


def test_an_existing_connection_is_kept_and_not_owned(stand_in):
    ray = stand_in(connected=True)
    module, owns = open_ray("10.0.0.9:6379")
    assert module is ray and not owns and ray.inits == []  # the caller's own ray.init stands; nobody shuts it


@pytest.mark.parametrize("error", [None, ConnectionError("refused")])
def test_forges_sigterm_handler_survives_ray_init(stand_in, error):
    stand_in(error=error)
    stop_on_sigterm()
    try:
        open_ray(None)
    except RayUnavailableError:
        pass
    assert stops_on_sigterm()


def test_the_executor_passes_its_options_and_reports_an_unreachable_cluster(stand_in, tmp_path):
    ray = stand_in(error=RuntimeError("no GCS at 10.0.0.9:6379"))
    with pytest.raises(RayUnavailableError, match="cannot connect to Ray at 10.0.0.9:6379"):
        RayExecutor(address="10.0.0.9:6379", py_modules=(str(tmp_path),), local_num_cpus=4)
    (init,) = ray.inits
    assert init["address"] == "10.0.0.9:6379" and "num_cpus" not in init  # a cluster has its own CPUs
    assert init["runtime_env"] == {"py_modules": [str(tmp_path.resolve())]}


def test_experiment_cells_on_an_unreachable_cluster_fail_clearly_and_lose_nothing(stand_in, tmp_path):
    stand_in(error=ConnectionError("Could not connect"))
    spec = ExperimentSpec(task="cheetah-run", methods=("forge-island",), seeds=(0, 1), cell_workers=2,
                          ray_address="10.0.0.9:6379",
                          settings=("designer=synthetic", "trainer=forge.testing.synthetic:train", "generations=1",
                                    "population=2", "islands=1", "capacity=2", "budget=10"))
    with pytest.raises(RayUnavailableError, match="10.0.0.9:6379"):
        run_experiment(spec, tmp_path / "E")
    store = ExperimentStore(tmp_path / "E")
    assert store.read_spec().same_grid(spec)  # `forge experiment resume E --ray-address ...` can continue it
    assert store.errors() == {}  # no cell is blamed for the cluster
