"""The pipeloc log, format version 1: topics, message schemas, names.

A log is an MCAP file whose messages are JSON documents described by JSON
Schemas (draft 2020-12), so any MCAP tool can read it and Foxglove can show
it. docs/log-format.md describes the whole format; this module holds the
names and schemas that the writer and the reader share.

Time base: a synthetic clock of one second per time step. The messages of
step ``t`` have ``log_time = t * NS_PER_STEP``; the maps are published at
time 0, before step 1. A log made from a recording (``pipeloc import-log``)
keeps the recording's clock instead: format version 2, metadata
``time_base: recording`` and ``time_origin_ns``, each step at its own time
(docs/log-format.md, "Time base").
"""

from __future__ import annotations

import json
import re
from functools import cache
from importlib import resources

from ..jsonio import dumps  # noqa: F401  (the encoder of every message; re-exported as schema.dumps)

LOG_FORMAT = "pipeloc-log"
LOG_FORMAT_VERSION = 1  # the step clock: log_time = step * NS_PER_STEP
LOG_FORMAT_VERSION_RECORDING = 2  # a recording's clock: version 1 plus time_base / time_origin_ns
LOG_FORMAT_VERSIONS = (LOG_FORMAT_VERSION, LOG_FORMAT_VERSION_RECORDING)
TIME_BASE_RECORDING = "recording"  # metadata time_base of a version 2 log

NS_PER_STEP = 1_000_000_000
FRAME_ID = "map"

METADATA_NAME = "pipeloc"  # the MCAP Metadata record; one key "json" holding a JSON document
METADATA_KEY = "json"
TRUE_MAP_NAME = "true.map"
BELIEVED_MAP_NAME = "believed.map"
MAP_MEDIA_TYPE = "application/json"

MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"

# ------------------------------------------------------------------ topics
TOPIC_MEASUREMENT = "/pipeloc/measurement"
TOPIC_TRUTH = "/pipeloc/truth"
TOPIC_TRUTH_POSE = "/truth/pose"
TOPIC_MAP_TRUE = "/map/true"
TOPIC_MAP_BELIEVED = "/map/believed"
ESTIMATE_PREFIX = "/pipeloc/estimate/"
EVENTS_PREFIX = "/pipeloc/events/"

_FILTER_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


def check_filter_name(name: str) -> str:
    """A filter name becomes part of topic names: letters, digits, ``_ . -`` only."""
    if not isinstance(name, str) or not _FILTER_NAME.match(name):
        raise ValueError(f"filter name {name!r} must be letters, digits, '_', '.' or '-'")
    return name


def estimate_topic(name: str) -> str:
    return ESTIMATE_PREFIX + check_filter_name(name)


def estimate_pose_topic(name: str) -> str:
    return f"/estimate/{check_filter_name(name)}/pose"


def estimate_particles_topic(name: str) -> str:
    return f"/estimate/{check_filter_name(name)}/particles"


def events_topic(name: str) -> str:
    return EVENTS_PREFIX + check_filter_name(name)


def events_log_topic(name: str) -> str:
    return f"/events/{check_filter_name(name)}/log"


# ----------------------------------------------------------------- schemas
_DRAFT = "https://json-schema.org/draft/2020-12/schema"

MEASUREMENT_SCHEMA = {
    "$schema": _DRAFT,
    "title": "pipeloc.Measurement",
    "description": "What the robot senses in one time step (paper II-B, II-C).",
    "type": "object",
    "properties": {
        "step": {"type": "integer", "minimum": 1, "description": "time step t (log_time = t s)"},
        "dx": {"type": "number", "description": "odometry: measured distance of the step, m (eq. 3 or 4)"},
        "bend": {
            "type": "number",
            "description": "gyro: heading change measured while moving along the pipe during the step, rad "
            "(0 on a straight pipe)",
        },
        "turn": {
            "type": ["number", "null"],
            "description": "gyro: turn measured at the node detected at the end of the step, rad (eq. 5); "
            "null when z is link or the node was missed; 0 for a false positive",
        },
        "z": {"enum": ["node", "link"], "description": "binary detection z_t: N (node) or L (link)"},
    },
    "required": ["step", "dx", "bend", "turn", "z"],
    "additionalProperties": False,
}

TRUTH_SCHEMA = {
    "$schema": _DRAFT,
    "title": "pipeloc.Truth",
    "description": "The robot's true pose at the end of a time step, in the true map.",
    "type": "object",
    "properties": {
        "step": {"type": "integer", "minimum": 1, "description": "time step t"},
        "element": {"enum": ["link", "node"], "description": "kind of the element i of the hybrid pose (eq. 1)"},
        "index": {"type": "integer", "minimum": 0, "description": "link or node index i in the true map"},
        "x": {"type": "number", "minimum": 0, "description": "distance along the link from its start node, m; 0 at a node"},
        "d": {
            "type": "integer",
            "description": "direction: +1/-1 along a link; at a node +k leaving by incidence k",
        },
        "gx": {"type": "number", "description": "global x, m (eq. 2)"},
        "gy": {"type": "number", "description": "global y, m (eq. 2)"},
        "theta": {"type": "number", "description": "global heading, rad, counter-clockwise from +x (eq. 2)"},
        "event": {
            "enum": ["none", "node", "missed_node", "false_positive"],
            "description": "what happened at nodes during the step",
        },
        "distance": {"type": "number", "minimum": 0, "description": "true distance travelled in the step, m"},
        "missed": {
            "type": "integer",
            "minimum": 0,
            "description": "nodes passed undetected during the step (false negatives); absent means 0",
        },
    },
    "required": ["step", "element", "index", "x", "d", "gx", "gy", "theta", "event", "distance"],
    "additionalProperties": False,
}

ESTIMATE_SCHEMA = {
    "$schema": _DRAFT,
    "title": "pipeloc.Estimate",
    "description": "A filter's estimate at the end of a time step, in the believed map.",
    "type": "object",
    "properties": {
        "step": {"type": "integer", "minimum": 1, "description": "time step t"},
        "element": {"enum": ["link", "node"], "description": "kind of the estimated element (eq. 1)"},
        "index": {"type": "integer", "minimum": 0, "description": "link or node index in the believed map"},
        "x": {"type": "number", "description": "distance along the link, m"},
        "d": {"type": "integer", "description": "direction (eq. 1)"},
        "gx": {"type": "number", "description": "global x, m (eq. 2)"},
        "gy": {"type": "number", "description": "global y, m (eq. 2)"},
        "theta": {"type": "number", "description": "global heading, rad (eq. 2)"},
        "spread": {
            "type": "number",
            "minimum": 0,
            "description": "weighted median distance of the particles (or the grid's mass) to the estimate, m",
        },
        "confidence": {
            "type": "number",
            "minimum": 0,
            "maximum": 1,
            "description": "the belief's probability that the robot is within the error threshold of the estimate",
        },
        "log_likelihood": {
            "type": "number",
            "description": "log of the step's measurement's likelihood under the filter's prediction (absent: none)",
        },
    },
    "required": ["step", "element", "index", "x", "d", "gx", "gy", "theta", "spread"],
    "additionalProperties": False,
}

EVENT_SCHEMA = {
    "$schema": _DRAFT,
    "title": "pipeloc.Event",
    "description": "What a filter detected about itself at a step (docs/log-format.md).",
    "type": "object",
    "properties": {
        "step": {"type": "integer", "minimum": 1, "description": "time step t"},
        "filter": {"type": "string", "description": "the filter"},
        "event": {"enum": ["lost", "recovered", "injected"], "description": "lost: its measurements became much less "
                  "likely than it is used to; recovered: no longer; injected: particles placed where the recent "
                  "detections are likely"},
        "detail": {"type": "object", "description": "the signal's values (w_fast, w_slow) or the particles injected"},
    },
    "required": ["step", "filter", "event", "detail"],
    "additionalProperties": False,
}

PIPELOC_SCHEMAS = {
    "pipeloc.Measurement": MEASUREMENT_SCHEMA,
    "pipeloc.Truth": TRUTH_SCHEMA,
    "pipeloc.Estimate": ESTIMATE_SCHEMA,
    "pipeloc.Event": EVENT_SCHEMA,
}

# Foxglove's own schemas, shipped in package data with their MIT licence.
FOXGLOVE_SCHEMA_FILES = {
    "foxglove.SceneUpdate": "SceneUpdate.json",
    "foxglove.PoseInFrame": "PoseInFrame.json",
    "foxglove.PosesInFrame": "PosesInFrame.json",
    "foxglove.Log": "Log.json",
}

TOPIC_SCHEMAS = {
    TOPIC_MEASUREMENT: "pipeloc.Measurement",
    TOPIC_TRUTH: "pipeloc.Truth",
    TOPIC_TRUTH_POSE: "foxglove.PoseInFrame",
    TOPIC_MAP_TRUE: "foxglove.SceneUpdate",
    TOPIC_MAP_BELIEVED: "foxglove.SceneUpdate",
}


def topic_schema(topic: str) -> str:
    """The schema name of a pipeloc topic (estimate topics included)."""
    if topic in TOPIC_SCHEMAS:
        return TOPIC_SCHEMAS[topic]
    if topic.startswith(ESTIMATE_PREFIX):
        return "pipeloc.Estimate"
    if topic.startswith("/estimate/") and topic.endswith("/pose"):
        return "foxglove.PoseInFrame"
    if topic.startswith("/estimate/") and topic.endswith("/particles"):
        return "foxglove.PosesInFrame"
    if topic.startswith(EVENTS_PREFIX):
        return "pipeloc.Event"
    if topic.startswith("/events/") and topic.endswith("/log"):
        return "foxglove.Log"
    raise KeyError(topic)


@cache
def schema_bytes(name: str) -> bytes:
    """The schema document registered in the MCAP file for schema ``name``."""
    if name in PIPELOC_SCHEMAS:
        return dumps(PIPELOC_SCHEMAS[name]).encode()
    if name in FOXGLOVE_SCHEMA_FILES:
        return resources.files("pipeloc_cli").joinpath("data", "foxglove", FOXGLOVE_SCHEMA_FILES[name]).read_bytes()
    raise KeyError(name)


def schema(name: str) -> dict:
    """The schema ``name`` as a dict (for validation)."""
    return json.loads(schema_bytes(name))
