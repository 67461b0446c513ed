"""A stand-in station for the plant tests and benchmark: results like stationd's, no cell.

`StandInStation` does on the bus what stationd does for the plant, from a Zenoh client session
of its own: it keeps every result it makes (newest last, as a store would) before publishing it
on `station/<id>/results/<body_id>`, publishes one calibration per robot on
`station/<id>/calibration/<robot>`, holds the liveliness token `station/<id>/alive`, and
answers `station/<id>/history/results/**` (newest first, paged by `limit` and `before` as
the daemon's: station/daemon/history.py; one reply per result on
`.../history/results/<body_id>/<result_id>`) and `.../history/calibration/**` as the daemon
does. Results are schema 1 with every feature of a features file (config/features.toml): the
deviations are drawn from a normal distribution (mm, in W), so verdicts and statuses vary.
"""

from __future__ import annotations

import json
import threading
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
import zenoh

from station.daemon.history import page_of
from station.features import FeatureList
from station.plant import keys
from station.zenoh_session import selector_parameters

ROBOTS = ("r1", "r2", "r3", "r4")


def encode(payload: dict[str, Any]) -> bytes:
    """A payload as the JSON bytes put on the bus."""
    return json.dumps(payload).encode()


def iso(t: datetime) -> str:
    return t.astimezone(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


class StandInStation:
    """One stand-in station (see the module docstring)."""

    def __init__(
        self,
        session: zenoh.Session,
        station_id: str,
        features: FeatureList,
        seed: int = 0,
        deviation_sigma_mm: float = 0.25,
        block: bool = False,
    ) -> None:
        """`block`: results put with congestion control BLOCK (wait for room in the routers'
        queues) instead of Zenoh's default DROP, which stationd uses."""
        self.session = session
        self.congestion = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self.id = station_id
        self.features = features
        self.rng = np.random.default_rng(seed)
        self.sigma = deviation_sigma_mm
        self.results: list[dict[str, Any]] = []
        self.cycle = 0
        self._lock = threading.Lock()
        self._calibrations: dict[str, dict[str, Any]] = {
            r: {
                "id": i + 1,
                "method": "posture" if r in ("r1", "r2") else "kinematic_compensated",
                "robots": [r],
                "versions": {},
                "created_utc": iso(datetime.now(UTC)),
                "software_version": "standin",
            }
            for i, r in enumerate(ROBOTS)
        }
        self._entities: list[Any] = [
            session.declare_queryable(
                keys.history_results(station_id), self._on_results, complete=True
            ),
            session.declare_queryable(
                keys.history_calibration(station_id), self._on_calibration, complete=True
            ),
            session.liveliness().declare_token(keys.alive(station_id)),
        ]
        # never put on: only asks the network whether a subscriber takes this station's results
        self._probe = session.declare_publisher(keys.results(station_id, "matching-probe"))

    def collected(self) -> bool:
        """Whether a subscriber of this station's results (the collector) is reachable now."""
        return self._probe.matching_status

    def close(self) -> None:
        for e in [*self._entities, self._probe]:
            e.undeclare()

    def publish_calibrations(self) -> None:
        for robot, summary in self._calibrations.items():
            payload = {"schema": 1, "robot": robot, "calibration": summary}
            self._put(keys.calibration(self.id, robot), payload)

    def make_result(self, body_id: str | None = None) -> dict[str, Any]:
        """The next cycle's result (kept, not yet published)."""
        with self._lock:
            self.cycle += 1
            cycle = self.cycle
        body = body_id or f"WSM{self.id.upper().replace('-', '')[:6]}{cycle:08d}"
        finished = datetime.now(UTC)
        feats = [self._feature(f) for f in self.features.features]
        statuses = {f["status"] for f in feats}
        verdict = (
            "NOK" if "NOK" in statuses else "INCOMPLETE" if "NOT_MEASURED" in statuses else "OK"
        )
        result = {
            "schema": 1,
            "result_id": f"{self.id}-{cycle:06d}-{body}",
            "station": self.id,
            "cycle": cycle,
            "body_id": body,
            "body_seq": cycle,
            "started": iso(finished - timedelta(seconds=41)),
            "finished": iso(finished),
            "verdict": verdict,
            "features": feats,
        }
        with self._lock:
            self.results.append(result)
        return result

    def publish(self, result: dict[str, Any], payload: bytes | None = None) -> None:
        """Publish a result; `payload`, if given, is its JSON already encoded (`encode`)."""
        key = keys.results(self.id, result["body_id"])
        data = encode(result) if payload is None else payload
        self.session.put(
            key, data, encoding=zenoh.Encoding.APPLICATION_JSON, congestion_control=self.congestion
        )

    def _put(self, key: str, payload: dict[str, Any]) -> None:
        self.session.put(key, encode(payload), encoding=zenoh.Encoding.APPLICATION_JSON)

    def _feature(self, f: Any) -> dict[str, Any]:
        rng = self.rng
        cal = self._calibrations[f.robot]
        base = {
            "id": f.id,
            "name": f.name,
            "kind": f.kind,
            "robot": f.robot,
            "posture": f.posture,
            "nominal_w_mm": list(f.nominal_mm),
            "tolerance_mm": f.tolerance_mm,
            "normal_tolerance_mm": f.normal_tolerance_mm,
            "calibration": {"method": cal["method"], "id": cal["id"]},
            "joints_deg": [round(float(v), 3) for v in rng.uniform(-90, 90, 6)],
            "timing_ms": {
                k: round(float(v), 1)
                for k, v in zip(
                    ("move", "joints", "capture", "vision"), rng.uniform(5, 900, 4), strict=True
                )
            },
        }
        if rng.random() < 0.01:
            return {
                **base,
                "status": "NOT_MEASURED",
                "reason": "no_stripe: the laser line was not found in the image",
                "measured_w_mm": None,
                "deviation_w_mm": None,
                "deviation_normal_mm": None,
                "diameter_mm": None,
                "quality": {"ok": False, "reason": "no_stripe"},
            }
        dev = rng.normal(0.0, self.sigma, 3)
        dev_n = float(dev @ np.array(f.normal))
        ok = abs(dev_n) <= f.normal_tolerance_mm and (
            f.kind != "hole" or float(np.linalg.norm(dev)) <= f.tolerance_mm
        )
        return {
            **base,
            "status": "OK" if ok else "NOK",
            "reason": None,
            "measured_w_mm": (np.array(f.nominal_mm) + dev).tolist(),
            "deviation_w_mm": dev.tolist(),
            "deviation_normal_mm": dev_n,
            "diameter_mm": None if f.diameter_mm is None else f.diameter_mm + rng.normal(0, 0.05),
            "quality": {"ok": True, "reason": None, "points": int(rng.integers(200, 900))},
        }

    # --- history (Zenoh threads) ------------------------------------------------------------

    def _on_results(self, query: zenoh.Query) -> None:
        try:
            page = page_of(selector_parameters(query))
        except ValueError as exc:
            query.reply_err(json.dumps({"ok": False, "error": str(exc)}))
            return
        with self._lock:
            newest = self.results[::-1]
        if page.before is not None:
            ids = [r["result_id"] for r in newest]
            if page.before not in ids:
                error = f"parameter before: no stored result {page.before!r}"
                query.reply_err(json.dumps({"ok": False, "error": error}))
                return
            newest = newest[ids.index(page.before) + 1 :]
        body = str(query.key_expr).split("/")[4:5]
        if body and body[0] not in ("*", "**"):
            newest = [r for r in newest if r["body_id"] == body[0]]
        wanted = zenoh.KeyExpr(str(query.key_expr))
        for r in newest[: page.limit]:
            key = keys.history_results_reply(self.id, r["body_id"], r["result_id"])
            if wanted.intersects(zenoh.KeyExpr(key)):
                query.reply(key, json.dumps(r), encoding=zenoh.Encoding.APPLICATION_JSON)

    def _on_calibration(self, query: zenoh.Query) -> None:
        wanted = zenoh.KeyExpr(str(query.key_expr))
        for robot, summary in self._calibrations.items():
            key = keys.history_calibration_reply(self.id, robot, summary["id"])
            if wanted.intersects(zenoh.KeyExpr(key)):
                payload = {"schema": 1, **summary, "robot": robot, "data": {}}
                query.reply(key, json.dumps(payload), encoding=zenoh.Encoding.APPLICATION_JSON)
