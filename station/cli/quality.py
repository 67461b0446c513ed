"""`stationctl report | spc`: quality views of the result history, fetched over Zenoh.

- `report --body-id ID --out DIR [--history N] [--baseline N]`: the body's newest result
  (`history/results/<body_id>`) charted against the newest N results (`history/results/**`;
  the daemon answers the newest 100) by `station.report.build.write_body_report`; prints the
  paths of the HTML and the PNG.
- `spc --feature F [--history N] [--baseline N] [--rules 1,2] [--json]`: for feature F
  (`F003`: all its characteristics) or one characteristic (`F003.X`), the I-MR limits from the
  first `--baseline` values, Cp/Cpk/Pp/Ppk and the Nelson rules that fire (docs/quality.md).
- `study repeatability|reproducibility --runs N [--body-id ID] [--out FILE] [--format json|csv]
  [--json] [--timeout S]`: `cmd/study`; follows the station's state (each run on stderr) until
  it is back in idle, then prints the stored study (`history/studies/<study_id>`): per
  characteristic σ, Cg, Cgk, %GRR, and the largest σ of x, y, z against the source paper's
  0.07 mm (table 2) or 0.13 mm (table 3); `--out` writes the record (JSON) or its rows (CSV).
`--baseline` defaults to 20 (the least SPC takes; the history holds 100), `--rules` to the
default rules of the daemon's alarms (`[quality] rules`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from station.api.models import RUNNING_STATES
from station.cli.connection import StationClient, StationError, connection_parent, follow_run
from station.cli.ops import fetch_results
from station.cli.options import guarded, key_chunk, positive_float, positive_int
from station.config import QualitySection
from station.quality.monitor import CharacteristicSpc, spc_of
from station.quality.spc import MIN_BASELINE_POINTS, RULES
from station.quality.studies import to_csv

DEFAULTS = QualitySection()


def run_report(args: argparse.Namespace) -> int:
    from station.report.build import ReportError, write_body_report  # matplotlib: lazily

    with StationClient(args) as client:
        mine = fetch_results(client, args.body_id, 1)
        if not mine:
            raise StationError(f"body {args.body_id}: no result in the history")
        history = fetch_results(client, None, args.history)
    try:
        paths = write_body_report(mine[0], history, args.out, args.baseline)
    except (ReportError, OSError) as exc:
        raise StationError(f"report: {exc}") from None
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    return 0


def _matches(name: str, feature: str) -> bool:
    return name == feature or name.rsplit(".", 1)[0] == feature


def spc_rows(charts: dict[str, CharacteristicSpc], feature: str) -> list[dict[str, Any]]:
    """The JSON of `stationctl spc`: one object per characteristic of `feature`."""
    rows = []
    for name, c in charts.items():
        if not _matches(name, feature):
            continue
        s, ch = c.series, c.series.characteristic
        row: dict[str, Any] = {
            "characteristic": name,
            "feature_id": ch.feature_id,
            "lsl_mm": ch.lower_mm,
            "usl_mm": ch.upper_mm,
            "n": len(s.values_mm),
            "missing": len(s.missing),
            "reason": c.reason,
            "limits": None,
            "capability": None,
            "alarms": [],
        }
        if c.chart is not None:
            lim = c.chart.limits
            ind, mr = lim.individuals, lim.moving_range
            row["limits"] = {
                "baseline_n": lim.baseline_n,
                "centre_mm": ind.centre,
                "sigma_within_mm": ind.sigma,
                "lcl_mm": ind.lcl,
                "ucl_mm": ind.ucl,
                "mr_centre_mm": mr.centre,
                "mr_ucl_mm": mr.ucl,
            }
            row["alarms"] = [
                {
                    "chart": a.chart,
                    "rule": a.rule,
                    "rule_text": RULES[a.rule],
                    "result_id": s.result_ids[a.index],
                    "body_id": s.body_ids[a.index],
                    "value_mm": float(c.chart.values[a.index]),
                }
                for a in c.chart.alarms
            ]
        if c.capability is not None:
            cap = c.capability
            row["capability"] = {
                "mean_mm": cap.mean,
                "sigma_overall_mm": cap.sigma_overall,
                "cp": cap.cp,
                "cpk": cap.cpk,
                "pp": cap.pp,
                "ppk": cap.ppk,
            }
        rows.append(row)
    return rows


def _num(value: float | None, fmt: str = "+.4f") -> str:
    return "-" if value is None else format(value, fmt)


def spc_text(rows: list[dict[str, Any]]) -> str:
    out = []
    for r in rows:
        out.append(
            f"{r['characteristic']}  (LSL {_num(r['lsl_mm'], '+.3f')}, USL "
            f"{_num(r['usl_mm'], '+.3f')} mm; {r['n']} values, {r['missing']} not measured)"
        )
        lim = r["limits"]
        if lim is None:
            out.append(f"  no chart: {r['reason']}")
            continue
        out.append(
            f"  I:  centre {_num(lim['centre_mm'])}  LCL {_num(lim['lcl_mm'])}  UCL "
            f"{_num(lim['ucl_mm'])}  σ within {lim['sigma_within_mm']:.4f} mm "
            f"(baseline {lim['baseline_n']})"
        )
        out.append(f"  MR: MR̄ {lim['mr_centre_mm']:.4f}  UCL {lim['mr_ucl_mm']:.4f} mm")
        cap = r["capability"]
        if cap is None:
            out.append(f"  no capability: {r['reason']}")
        else:
            out.append(
                f"  Cp {_num(cap['cp'], '.2f')}  Cpk {cap['cpk']:.2f}  Pp {_num(cap['pp'], '.2f')}"
                f"  Ppk {cap['ppk']:.2f}"
            )
        if not r["alarms"]:
            out.append("  no rule fires")
        for a in r["alarms"]:
            out.append(
                f"  {a['chart']} rule {a['rule']} ({a['rule_text']}): {a['body_id']} "
                f"{a['result_id']} {a['value_mm']:+.4f}"
            )
    return "\n".join(out)


def run_spc(args: argparse.Namespace) -> int:
    with StationClient(args) as client:
        history = fetch_results(client, None, args.history)
    if not history:
        raise StationError("no results in the history: no baseline for SPC")
    rows = spc_rows(spc_of(history, args.baseline, args.rules), args.feature)
    if not rows:
        raise StationError(
            f"--feature {args.feature}: no such feature or characteristic in the "
            f"{len(history)} results (e.g. F003 or F003.X)"
        )
    print(json.dumps(rows, indent=2) if args.json else spc_text(rows))
    return 0


def study_text(record: dict[str, Any]) -> str:
    sigma, cmp = record.get("max_sigma_mm"), record["compare"]
    head = (
        f"{record['study_id']}: {record['kind']} of body {record['body_id']}, "
        f"{record['runs']} runs ({record['loads']} loads)"
    )
    verdict = (
        "no characteristic measured in every run"
        if sigma is None
        else f"largest σ of x, y, z {sigma:.4f} mm; {cmp['what']}: {cmp['sigma_mm']} mm"
    )
    lines = [head, verdict, "characteristic       n   σ mm     Cg     Cgk   %GRR"]
    for r in record["rows"]:
        if r["error"]:
            lines.append(f"{r['characteristic']:<18} {r['n']:>3}   {r['error']}")
            continue
        lines.append(
            f"{r['characteristic']:<18} {r['n']:>3} {r['sigma_mm']:7.4f} {r['cg']:6.2f} "
            f"{_num(r['cgk'], '6.2f'):>6} {_num(r['pct_grr'], '6.1f'):>6}"
        )
    return "\n".join(lines)


def run_study(args: argparse.Namespace) -> int:
    payload: dict[str, Any] = {"kind": args.kind, "runs": args.runs}
    if args.body_id:
        payload["body_id"] = args.body_id
    with StationClient(args) as client:
        events = client.subscribe(client.keys.state)
        reply = client.command("study", payload)
        study_id = str(reply["study_id"])
        print(f"{study_id} started on station {client.station}", file=sys.stderr)
        follow_run(
            client,
            events,
            study_id,
            args.timeout,
            running=RUNNING_STATES,
            finished="stored",
            echo=True,
        )
        records = client.history("studies", study_id)
    if len(records) != 1:
        raise StationError(f"history/studies/{study_id}: {len(records)} records, expected 1")
    record = records[0]
    if args.out:
        text = to_csv(record) if args.format == "csv" else json.dumps(record, indent=1)
        try:
            Path(args.out).write_text(text, encoding="utf-8", newline="")
        except OSError as exc:
            raise StationError(f"--out {args.out}: {exc.strerror or exc}") from None
    if args.json:
        print(json.dumps({k: v for k, v in record.items() if k != "results"}, indent=2))
    else:
        print(study_text(record))
    return 0


def rule_list(text: str) -> list[int]:
    """`1,2,5` -> [1, 2, 5]: distinct Nelson rules 1-8."""
    try:
        rules = [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected rules 1-8 like 1,2,5; got {text!r}") from None
    if any(r not in RULES for r in rules) or len(set(rules)) != len(rules):
        raise argparse.ArgumentTypeError(f"expected distinct rules 1-8, got {text!r}")
    return sorted(rules)


def baseline(text: str) -> int:
    n = positive_int(text)
    if n < MIN_BASELINE_POINTS:
        raise argparse.ArgumentTypeError(f"a baseline needs at least {MIN_BASELINE_POINTS} values")
    return n


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    conn = connection_parent()
    p = subparsers.add_parser("report", parents=[conn], help="a body's HTML and PNG report")
    p.add_argument("--body-id", type=key_chunk, required=True)
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the HTML and PNG")
    p.add_argument("--history", type=positive_int, default=100, help="newest N results (100)")
    p.add_argument(
        "--baseline", type=baseline, default=MIN_BASELINE_POINTS, help="SPC baseline (20)"
    )
    p.set_defaults(func=guarded(run_report))

    p = subparsers.add_parser("spc", parents=[conn], help="I-MR, capability and rules of a feature")
    p.add_argument("--feature", required=True, help="feature (F003) or characteristic (F003.X)")
    p.add_argument("--history", type=positive_int, default=100, help="newest N results (100)")
    p.add_argument(
        "--baseline", type=baseline, default=MIN_BASELINE_POINTS, help="SPC baseline (20)"
    )
    p.add_argument(
        "--rules", type=rule_list, default=DEFAULTS.rules, help="Nelson rules, e.g. 1,2,5"
    )
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    p.set_defaults(func=guarded(run_spc))

    p = subparsers.add_parser("study", parents=[conn], help="run a gauge study on the station")
    p.add_argument("kind", choices=("repeatability", "reproducibility"))
    p.add_argument("--runs", type=positive_int, required=True, help="measurements of the body")
    p.add_argument("--body-id", type=key_chunk, help="the body the line must present")
    p.add_argument("--out", metavar="FILE", help="write the study (--format) to FILE")
    p.add_argument("--format", choices=("json", "csv"), default="json", help="of --out (json)")
    p.add_argument("--json", action="store_true", help="print the record (without the runs)")
    p.add_argument(
        "--timeout", type=positive_float, default=7200.0, metavar="S", help="wait (7200 s)"
    )
    p.set_defaults(func=guarded(run_study))
