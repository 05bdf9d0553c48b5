"""`accelcal still`: list the still periods of a recording."""

from __future__ import annotations

import argparse
from typing import Any

from ._options import (
    check_paths,
    json_flag,
    opened,
    output_flag,
    plain,
    print_json,
    progress,
    read_flags,
    read_keywords,
    still_flags,
    still_keywords,
)

__all__ = ["register"]


def register(sub: Any) -> None:
    """Add `still` to the `accelcal` sub-parsers `sub`."""
    s = sub.add_parser("still", help="list the still periods of a recording")
    s.add_argument("input")
    output_flag(s, "-o", "--output", help="write the periods as a table (.csv, .parquet)")
    json_flag(s, "the periods")
    read_flags(s)
    still_flags(s)
    s.set_defaults(func=_cmd_still)


def _cmd_still(args: argparse.Namespace) -> int:
    from ..pipeline import to_stream
    from ..still import find_still

    check_paths({"the input": args.input}, {"-o": args.output})
    if args.output is not None:
        from ..io.writers import output_format

        output_format(args.output)
    stream = opened(to_stream, args.input, **read_keywords(args))
    update, close = progress(stream.n_samples or stream.n_estimate, "still periods")
    try:
        periods = find_still(stream, **still_keywords(args), progress=update)
    finally:
        close()
    cols = periods.to_columns()
    if args.output is not None:
        from ..io.writers import write_columns

        write_columns(args.output, cols)
    if args.json:
        rows = [{k: plain(v[i]) for k, v in cols.items()} for i in range(len(periods))]
        print_json({"threshold": periods.threshold, "units": periods.units,
                    "periods": rows})
        return 0
    from ..summary import format_still

    print(format_still(periods, stream.metadata))
    return 0
