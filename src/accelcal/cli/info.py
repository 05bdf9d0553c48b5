"""`accelcal info`: what an input file holds (format, channels or topics, samples, rate, span,
units, what would be read), as a short text block or as JSON."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from .._clock import clock_text
from ._flags import flagged
from ._options import json_flag, print_json, read_flags, read_keywords

__all__ = ["format_info", "register"]


def register(sub: Any) -> None:
    """Add `info` to the `accelcal` sub-parsers `sub`."""
    s = sub.add_parser("info", help="describe an input file (table, device file, ROS bag, "
                                    "PX4 ULog)")
    s.add_argument("input", help="the file (a ROS 2 bag: its folder)")
    json_flag(s, "the description")
    read_flags(s)
    s.set_defaults(func=_cmd_info)


def _cmd_info(args: argparse.Namespace) -> int:
    from ..io.fileinfo import file_info

    # info lists every topic and instance a log holds: --topic/--instance choose nothing here
    keywords = {k: v for k, v in read_keywords(args).items()
                if v is not None and k not in ("topic", "instance")}
    info = file_info(args.input, **keywords)
    if args.json:
        print_json(info)
    else:
        print(format_info(info))
    return 0


# --------------------------------------------------------------------------------------
# text


def format_info(info: dict[str, Any]) -> str:
    """The `file_info` dict as an aligned text block, one fact per line."""
    rows: list[tuple[str, str]] = [("file", str(info["path"]))]
    fmt = info.get("format") or "unknown"
    rows.append(("format", f"{fmt} ({info['reader']})" if info.get("reader") else fmt))
    rows += _ROWS[info["input"]](info)
    if info.get("damage"):
        rows.append(("damage", str(info["damage"])))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}".rstrip() for k, v in rows)


def _rate(hz: float | None) -> str:
    return "-" if hz is None else f"{hz:.4g} Hz"


def _seconds(s: float | None) -> str:
    return "-" if s is None else f"{s:.3f} s" if s < 100 else f"{s:.1f} s"


def _when(info: dict[str, Any]) -> str:
    t = info.get("start")
    if t is None:
        return ""
    if t < 1e8:  # not a date: seconds since the start or since boot
        return f" from t = {t:.3f} s"
    return f" from {clock_text(info.get('start_time'))}"


def _table(rows: list[list[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]


def _samples(info: dict[str, Any]) -> list[tuple[str, str]]:
    rows = [
        ("samples", f"{info['samples']}"),
        ("rate", _rate(info.get("rate_hz"))),
        ("span", _seconds(info.get("span_s")) + _when(info)),
        ("units", str(info.get("units"))),
        ("channels", ", ".join(info.get("channels", []))),
    ]
    if info.get("columns"):
        cols = info["columns"]
        text = (", ".join(f"{k}={v}" for k, v in cols.items() if v is not None)
                if isinstance(cols, dict) else ", ".join(map(str, cols)))
        rows.append(("columns", text))
    meta = info.get("metadata") or {}
    for key in ("device", "serial", "range_g"):
        if meta.get(key) not in (None, ""):
            rows.append((key.replace("_", " "), str(meta[key])))
    return rows


def _bag(info: dict[str, Any]) -> list[tuple[str, str]]:
    rows = [("span", _seconds(info.get("span_s")) + _when(info)
             + " (the bag: log times of all its topics)")]
    topics = [[t["name"], t["type"], f"{t['messages']} msgs" if t["messages"] is not None
               else "? msgs", _rate(t.get("rate_hz")) if "rate_hz" in t else "",
               t.get("units") or ""] for t in info["topics"]]
    lines = _table(topics) if topics else ["none"]
    rows += [("topics" if i == 0 else "", line) for i, line in enumerate(lines)]
    d = info["default"]
    why = flagged(d["why"])
    rows.append(("reads", f"{d['topic']} ({why})" if d["topic"] else
                 f"nothing by default: {why}"))
    m = info.get("magnetometer")
    if m is not None:
        rows.append(("", f"{m['topic']} as the magnetometer ({m['why']}; tesla read as uT)"
                     if m["topic"] else "no magnetometer by default: "
                                        + flagged(m["why"], rename={"topic": "mag_topic"})))
    return rows


def _ulog(info: dict[str, Any]) -> list[tuple[str, str]]:
    system = " ".join(info.get("system", {}).get(k, "") for k in ("sys_name", "ver_hw")).strip()
    rows = [("system", system)] if system else []
    d = info["default"]
    if d["topic"] is not None and info.get("start") is not None:
        rows.append(("span", f"{_seconds(info.get('span_s'))} from t = {info['start']:.3f} s "
                             f"({d['topic']} instance {d['instance']}, the samples read)"))
    if info.get("log_span_s") is not None:
        rows.append(("log", f"{_seconds(info['log_span_s'])} from t = {info['log_start']:.3f} "
                            "s (the whole log; times in s since boot)"))
    msgs = [[m["name"], f"instance {m['instance']}", f"{m['samples']} samples",
             _rate(m["rate_hz"]), m["units"], "calibrated by PX4" if m["calibrated"] else "raw"]
            for m in info["messages"]]
    lines = _table(msgs) if msgs else ["none"]
    rows += [("messages" if i == 0 else "", line) for i, line in enumerate(lines)]
    drop = info.get("dropouts") or {}
    if drop.get("count"):
        rows.append(("dropouts", f"{drop['count']} ({drop['total_ms']} ms lost by the logger)"))
    why = flagged(d["why"])
    rows.append(("reads", f"{d['topic']} instance {d['instance']} ({why})" if d["topic"]
                 else f"nothing by default: {why}"))
    return rows


_ROWS: dict[str, Callable[[dict[str, Any]], list[tuple[str, str]]]] = {
    "table": _samples,
    "device": _samples,
    "ros bag": _bag,
    "ulog": _ulog,
}
