"""Write a copy of a detector weights file with other decoding options (the network's weights untouched).

The decoding options (``detect.config.DecodeConfig``: peak threshold, peak distance, mask radius, flip averaging)
are stored in the weights file and read by ``shapo infer``; training writes the ones it ran with. This sets them
after training, e.g. the shipped detector's flip averaging (weights_spec/detector_default.yaml):

    python scripts/set_detector_decode.py runs/flip/detector/detector.pt src/shapo_cli/data/detector_default.pt \\
        flip_average=true

Values are read as YAML scalars (``true``, ``0.3``, ``1``); an unknown option or a wrong type is an error.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import yaml

from shapo_cli.detect.config import config_from_dict, config_to_dict
from shapo_cli.detect.weights import export_weights, load_detector, load_detector_file
from shapo_cli.errors import ShapoError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", type=Path, help="Detector weights (or checkpoint) to read.")
    ap.add_argument("out", type=Path, help="Weights file to write (atomically).")
    ap.add_argument("options", nargs="+", help="KEY=VALUE decoding options.")
    args = ap.parse_args(argv)
    try:
        model, cfg = load_detector(args.src)
        decode = config_to_dict(cfg)["decode"]
        for item in args.options:
            key, sep, value = item.partition("=")
            if not sep or key not in decode:
                raise ShapoError(f"{item!r}: expected KEY=VALUE with KEY one of {', '.join(decode)}")
            parsed = yaml.safe_load(value)
            kind = type(decode[key])
            if not (type(parsed) is kind or (kind is float and type(parsed) is int)):
                raise ShapoError(f"{item!r}: {key} takes a {kind.__name__}, got {value!r}")
            decode[key] = kind(parsed)
        cfg = replace(cfg, decode=config_from_dict({"decode": decode}, cfg, "decode options").decode)
        meta = load_detector_file(args.src, None).get("meta") or {}
        export_weights(args.out, model, cfg, meta)
    except ShapoError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {args.out}: decode {config_to_dict(cfg)['decode']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
