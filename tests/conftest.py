import dataclasses
import gc
import json
from collections import Counter
from collections.abc import Mapping
from pathlib import Path

import jsonschema
import msgpack
import numpy as np
import pytest

from swarm.tools.record.mcap_file import read_recording
from swarm.wire import Array, json_view
from swarm.world.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


def encode_array(a: np.ndarray) -> dict:
    """An array as the wire carries it, in its own dtype: for tests that build raw maps."""
    a = np.ascontiguousarray(a)
    return Array(a.dtype.newbyteorder("<").str if a.dtype.byteorder == ">" else a.dtype.str,
                 (None,) * a.ndim).encode(a)


def with_law(scenario, law):
    return dataclasses.replace(scenario, controller=dataclasses.replace(scenario.controller, law=law))


@pytest.fixture(scope="session")
def diamond():
    return load_scenario(SCENARIOS / "diamond.toml")


@pytest.fixture(scope="session")
def free():
    return load_scenario(SCENARIOS / "free.toml")


@pytest.fixture
def startup_s() -> float:
    """How long `swarm up --help` takes here and now (s): the interpreter and every import
    of the heaviest verb. "At once" is measured beyond it, so a loaded machine's slow
    start is not taken for a refusal that came late."""
    import subprocess
    import sys
    import time
    start = time.monotonic()
    subprocess.run([sys.executable, "-m", "swarm.cli", "up", "--help"], capture_output=True, timeout=300, check=True)
    return time.monotonic() - start


@pytest.fixture(autouse=True)
def _own_runtime_dir(tmp_path_factory, monkeypatch):
    """Each test its own directory of runs (tools/run/registry.py), inherited by the
    processes it starts: a `swarm status` without --connect never finds another test's
    run, nor a run of someone else's on this machine."""
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path_factory.mktemp("runtime")))


@pytest.fixture(autouse=True)
def _collect_native_objects_here(request):
    """After a test that held zenoh sessions or foxglove-sdk objects, collect its garbage
    in the main thread. Left to chance, a later collection may run their native
    finalizers inside whichever zenoh callback thread happens to trigger it."""
    yield
    if request.node.get_closest_marker("integration") or request.node.module.__name__ == "test_view_feed":
        gc.collect()


def check_against_recorded_schemas(path: Path) -> Counter:
    """Every message of a recording validates against its channel's own recorded
    schema, and its fields are exactly the schema's properties. Returns the
    number of messages checked per schema (shared by the contract and recording tests)."""
    recording = read_recording(path)
    validators = {sid: jsonschema.Draft202012Validator(json.loads(s.data)) for sid, s in recording.schemas.items()}
    schema_of = {c.topic: c.schema_id for c in recording.channels.values()}
    checked: Counter = Counter()
    for m in recording.messages:
        validator = validators[schema_of[m.topic]]
        message = json_view(msgpack.unpackb(m.data, raw=False))
        errors = sorted(validator.iter_errors(message), key=str)
        assert not errors, f"{m.topic}: {errors[0].message} at {list(errors[0].absolute_path)}"
        schema = validator.schema
        assert isinstance(schema, Mapping), m.topic   # every schema of ours is an object, never `true`/`false`
        assert set(message) == set(schema["properties"]), m.topic
        checked[schema["title"]] += 1
    return checked
