"""The teleop wire protocol: valid frames parse, and anything else (random JSON, wrong types,
NaN/inf, huge arrays, deep nesting, binary) is a MessageError naming the field, never another
exception."""

from __future__ import annotations

import contextlib
import copy
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cwi.deploy.teleop.messages import (
  MAX_MESSAGE_BYTES,
  Calibrate,
  MessageError,
  XrFrame,
  parse_message,
)
from cwi.deploy.teleop.testing import scripted_message

VALID = scripted_message(1.3)

json_values = st.recursive(
  st.none()
  | st.booleans()
  | st.integers()
  | st.floats(allow_nan=False, allow_infinity=False)
  | st.text(max_size=20),
  lambda children: (
    st.lists(children, max_size=6) | st.dictionaries(st.text(max_size=8), children, max_size=6)
  ),
  max_leaves=30,
)


def _paths(value, prefix=()):
  yield prefix
  if isinstance(value, dict):
    for key, child in value.items():
      yield from _paths(child, (*prefix, key))
  elif isinstance(value, list):
    for i, child in enumerate(value):
      yield from _paths(child, (*prefix, i))


PATHS = [p for p in _paths(VALID) if p]


def _replace(message: dict, path: tuple, value) -> dict:
  out = copy.deepcopy(message)
  node = out
  for key in path[:-1]:
    node = node[key]
  node[path[-1]] = value
  return out


def test_valid_messages_parse():
  frame = parse_message(json.dumps(VALID))
  assert isinstance(frame, XrFrame) and frame.t == pytest.approx(1.3)
  assert frame.left is not None and frame.left.stick == (0.0, -0.2)
  np.testing.assert_allclose(np.linalg.norm(frame.head.quat), 1.0)
  assert isinstance(parse_message('{"v": 1, "type": "calibrate"}'), Calibrate)
  assert isinstance(parse_message(json.dumps({**VALID, "left": None})), XrFrame)


@pytest.mark.parametrize(
  ("raw", "field", "expected"),
  [
    (b'{"v": 1}', "", "binary"),
    ("{nope", "", "valid JSON"),
    ("[" * 10_000, "", "valid JSON"),
    (json.dumps({**VALID, "v": 2}), "v", "protocol version 1"),
    (json.dumps({**VALID, "type": "move"}), "type", "'xr' or 'calibrate'"),
    (json.dumps({**VALID, "extra": 1}), "extra", "no such field"),
    (json.dumps({k: v for k, v in VALID.items() if k != "head"}), "head", "required"),
    (json.dumps(_replace(VALID, ("t",), True)), "t", "a number, got bool"),
    (json.dumps(_replace(VALID, ("head", "pos"), [0, 1])), "head.pos", "3 numbers, got 2"),
    (json.dumps(_replace(VALID, ("head", "pos", 1), 1e3)), "head.pos[1]", "in [-20, 20]"),
    (json.dumps(_replace(VALID, ("head", "quat"), [0, 0, 0, 0.1])), "head.quat", "unit quat"),
    (json.dumps(VALID).replace("1.65", "NaN"), "", "NaN is not allowed"),
    (json.dumps(VALID).replace("1.65", "1e999"), "head.pos[1]", "finite"),
    (json.dumps(_replace(VALID, ("left", "buttons"), [0] * 17)), "left.buttons", "at most 16"),
    (json.dumps(_replace(VALID, ("right", "axes", 3), 1.5)), "right.axes[3]", "in [-1, 1]"),
    (json.dumps(_replace(VALID, ("right", "buttons", 0), "1")), "right.buttons[0]", "a number"),
    (json.dumps(_replace(VALID, ("left",), [])), "left", "a JSON object"),
    ('{"v": 1, "type": "calibrate", "now": true}', "now", "no such field"),
    (" " * (MAX_MESSAGE_BYTES + 1), "", f"at most {MAX_MESSAGE_BYTES} bytes"),
  ],
)
def test_bad_messages_name_the_field(raw, field, expected):
  with pytest.raises(MessageError) as error:
    parse_message(raw)
  assert error.value.field == field
  assert expected in error.value.expected


def _parse_or_reject(raw) -> None:
  with contextlib.suppress(MessageError):
    parse_message(raw)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(value=json_values)
def test_random_json_never_raises_anything_else(value):
  _parse_or_reject(json.dumps(value))


@settings(max_examples=300, deadline=None)
@given(path=st.sampled_from(PATHS), value=json_values)
def test_mutated_fields_never_raise_anything_else(path, value):
  _parse_or_reject(json.dumps(_replace(VALID, path, value)))


@settings(max_examples=200, deadline=None)
@given(data=st.binary(max_size=2048) | st.text(max_size=2048))
def test_arbitrary_frames_never_raise_anything_else(data):
  _parse_or_reject(data)


@settings(max_examples=50, deadline=None)
@given(
  path=st.sampled_from(PATHS),
  kind=st.sampled_from(["nan", "inf", "-inf", "huge", "deep", "bigint"]),
)
def test_hostile_values_are_rejected(path, kind):
  text = json.dumps(_replace(VALID, path, "@@"))
  value = {
    "nan": "NaN",
    "inf": "Infinity",
    "-inf": "-Infinity",
    "huge": json.dumps(list(range(5000))),
    "deep": "[" * 5000 + "]" * 5000,
    "bigint": "9" * 5000,
  }[kind]
  with pytest.raises(MessageError):
    parse_message(text.replace('"@@"', value))
