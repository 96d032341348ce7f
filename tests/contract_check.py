"""Checking a recording against the schemas it carries (shared by the contract and recording tests)."""

from __future__ import annotations

import json
from collections import Counter

import jsonschema
import msgpack

from swarm.tools.record.mcap_file import read_recording
from swarm.wire import json_view


def check_against_recorded_schemas(path) -> Counter:
    """Every message of a recording validates against its channel's own recorded
    schema, and its fields are exactly the schema's properties. Returns the
    number of messages checked per schema."""
    recording = read_recording(path)
    validators = {sid: jsonschema.Draft202012Validator(json.loads(s.data)) for sid, s in recording.schemas.items()}
    schema_of = {c.topic: c.schema_id for c in recording.channels.values()}
    checked: Counter = Counter()
    for m in recording.messages:
        validator = validators[schema_of[m.topic]]
        message = json_view(msgpack.unpackb(m.data, raw=False))
        errors = sorted(validator.iter_errors(message), key=str)
        assert not errors, f"{m.topic}: {errors[0].message} at {list(errors[0].absolute_path)}"
        assert set(message) == set(validator.schema["properties"]), m.topic
        checked[validator.schema["title"]] += 1
    return checked
