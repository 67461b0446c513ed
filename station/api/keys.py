"""Every Zenoh key of a station: `station/<id>/...` (docs/zenoh-api.md). No key string is
built anywhere else."""

from __future__ import annotations

from dataclasses import dataclass

ROOT = "station"
COMMANDS = (
    *("measure", "calibrate", "study", "abort", "ack", "activate", "reset", "status"),
    "drift-check",  # the drift check on the reference artefacts (docs/quality.md)
)
TOPICS = ("state", "progress", "prompt")  # declared publishers
HISTORY_KINDS = ("results", "calibration", "studies")
HISTORY_SHAPES = {"results": "<body_id>/<result_id>", "calibration": "<robot>/<cal_id>"}
HISTORY_SHAPES["studies"] = "<study_id>"
# history/results selector parameters: `limit` results a reply set (1..max) and `before` a
# result id (page back from it), e.g. station/<id>/history/results/**?limit=500;before=<id>
HISTORY_LIMIT_DEFAULT, HISTORY_LIMIT_MAX = 100, 1000


@dataclass(frozen=True)
class StationKeys:
    """The keys of station `station_id` (a safe key chunk, see models.SAFE_KEY_CHUNK)."""

    station_id: str

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.station_id}"

    @property
    def everything(self) -> str:
        """`station/<id>/**`: one subscriber for every publication of the station."""
        return f"{self.prefix}/**"

    def command(self, name: str) -> str:
        """`station/<id>/cmd/<name>` (a queryable); `*` for every command."""
        return f"{self.prefix}/cmd/{name}"

    def topic(self, name: str) -> str:
        """`station/<id>/state`, `.../progress` or `.../prompt`."""
        if name not in TOPICS:
            raise ValueError(f"topic: {name!r} is not one of {', '.join(TOPICS)}")
        return f"{self.prefix}/{name}"

    @property
    def state(self) -> str:
        return self.topic("state")

    @property
    def progress(self) -> str:
        return self.topic("progress")

    @property
    def prompt(self) -> str:
        return self.topic("prompt")

    def results(self, body_id: str = "*") -> str:
        """`station/<id>/results/<body_id>`: a committed cycle result."""
        return f"{self.prefix}/results/{body_id}"

    def calibration(self, robot: str = "*") -> str:
        """`station/<id>/calibration/<robot>`: a robot's newly active calibration."""
        return f"{self.prefix}/calibration/{robot}"

    def history(self, kind: str, rest: str = "**") -> str:
        """`station/<id>/history/<kind>/<rest>`: results (<body_id>/<result_id>),
        calibration (<robot>/<cal_id>) or studies (<study_id>) records."""
        if kind not in HISTORY_KINDS:
            raise ValueError(f"history: {kind!r} is not one of {', '.join(HISTORY_KINDS)}")
        return f"{self.prefix}/history/{kind}/{rest}" if rest else f"{self.prefix}/history/{kind}"

    @property
    def alive(self) -> str:
        """The liveliness token `station/<id>/alive` while the daemon runs."""
        return f"{self.prefix}/alive"

    def alarm(self, kind: str = "*", name: str = "*") -> str:
        """`station/<id>/alarm/<kind>/<name>`: an alarm (kind `spc`: a control-chart rule;
        kind `drift`: robot `name` drifted since its calibration)."""
        return f"{self.prefix}/alarm/{kind}/{name}"

    @property
    def drift_check(self) -> str:
        """`station/<id>/cmd/drift-check`: measure the reference artefacts now."""
        return self.command("drift-check")

    def drift_alarm(self, robot: str) -> str:
        """`station/<id>/alarm/drift/<robot>`: the robot needs recalibration."""
        return self.alarm("drift", robot)

    def topic_of(self, key: str) -> str:
        """What a publication key is: "state", "progress", "prompt", "results",
        "calibration", "alarm", or "" for a key that is none of them."""
        if not key.startswith(self.prefix + "/"):
            return ""
        rest = key[len(self.prefix) + 1 :]
        if rest in TOPICS:
            return rest
        head, _, tail = rest.partition("/")
        if head in ("results", "calibration") and tail and "/" not in tail:
            return head
        if head == "alarm" and tail.count("/") == 1 and all(tail.split("/")):
            return head
        return ""
