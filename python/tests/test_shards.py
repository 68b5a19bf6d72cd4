"""Shards read by an independent producer's reader: the official `mcap` package walks every
record, and each JSON message is validated against the JSON Schema its own shard carries
(`jsonschema`, draft 2020-12). Covers a shard written before damage onsets existed and an
onset set (`zlik.Trial` schema version 2). Needs ZLIK_TEST_DATA (scripts/python_test.sh:
the tiny study's test_fwd_test, beside which test_fwd_onset lies)."""
import json
import os
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[2]
OLD_SHARD = ROOT / "kernels_tests/fixtures/shards/v1_written_2026-12-15.mcap"
ONSET_SET = Path(os.environ["ZLIK_TEST_DATA"]).parent / "test_fwd_onset"


def records(path):
    """(channel, schema JSON, message JSON) of every /zlik/* message, checked as it goes."""
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=["/zlik/trial", "/zlik/step"]):
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            yield channel, json.loads(schema.data), json.loads(message.data)


def validate(path):
    """Every message valid under its channel's schema; returns (trial channel version, trials).
    One validator per schema: `jsonschema.validate` would re-check the schema for each of
    the thousands of step messages, which is most of the cost."""
    versions, trials, steps, validators = set(), [], 0, {}
    for channel, schema, msg in records(path):
        key = json.dumps(schema, sort_keys=True)
        if key not in validators:
            jsonschema.Draft202012Validator.check_schema(schema)
            validators[key] = jsonschema.Draft202012Validator(schema)
        validators[key].validate(msg)
        if channel.topic == "/zlik/trial":
            versions.add(channel.metadata.get("zlik.schema_version", "1"))
            trials.append(msg)
        else:
            steps += 1
    assert trials and steps, path
    assert len(versions) == 1, versions
    return versions.pop(), trials


def test_a_shard_from_before_onsets_validates_as_version_1():
    version, trials = validate(OLD_SHARD)
    assert version == "1"
    assert all("onset" not in t for t in trials)


def test_onset_shards_validate_as_version_2_with_their_records():
    shards = sorted(ONSET_SET.glob("*.mcap"))
    assert shards, f"no onset set at {ONSET_SET}"
    seen = 0
    for path in shards:
        version, trials = validate(path)
        assert version == "2", path
        for t in trials:
            o = t.get("onset")
            if t["damage_class"] == "none":
                assert o is None, t["trial_id"]
                continue
            seen += 1
            assert 4.0 <= o["onset_s"] <= 12.0 and o["deflate_s"] >= 0 and o["collapse_s"] >= 0
            assert o["description_before"] != t["description"]
            assert all(w.get("puncture", 0) == 0 for w in o["health_before"]["wheels"])
    assert seen > 0


def test_the_onset_record_is_part_of_version_2s_schema_only():
    """A version-2 record is not a silent extension of version 1: its schema names the
    field (with additionalProperties closed inside it), version 1's does not."""
    (_, v2, _) = next(records(sorted(ONSET_SET.glob("*.mcap"))[0]))
    (_, v1, _) = next(records(OLD_SHARD))
    assert "onset" in v2["properties"] and "onset" not in v1["properties"]
    bad = {"onset_s": 1.0, "deflate_s": 0.1, "collapse_s": 0.1, "health_before": {}, "description_before": "x",
           "extra": 1}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, v2["properties"]["onset"])
