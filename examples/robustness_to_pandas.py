#!/usr/bin/env python3
"""A small robustness study (Monte Carlo over the vehicle's parameter uncertainty) read back into pandas.

    python examples/robustness_to_pandas.py [--runs 8] [--duration SECONDS] [--out runs/robustness_example]

Shows: the study run through the top-level API (``sc.robustness`` on the Section 4.3 path,
the uncertainty of ``models/uncertainty/yang2023.toml``, the controller flying the nominal
vehicle), then its folder read back as data (``sc.read_study(out).to_pandas()``: one row a
run, units in ``df.attrs["units"]``) and the runs grouped by pass/fail. The study resumes
where it stopped; ``--fresh`` starts over.
"""
import argparse

import supercav_casadi as sc


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=8, help="samples of the uncertain parameters")
    ap.add_argument("--duration", type=float, default=None, help="simulated time a run [s] (default: the whole path)")
    ap.add_argument("--out", default="runs/robustness_example")
    ap.add_argument("--fresh", action="store_true", help="start over in a folder that holds another study")
    a = ap.parse_args(argv)
    model = sc.load_model()
    scenario = sc.robustness_scenario(model, sc.load_scenario(), "path", duration=a.duration)
    study = sc.RobustnessStudy(sc.load_uncertainty(params=model.params), runs=a.runs, seed=0)
    summary = sc.robustness(model, scenario, sc.RunOptions(out=a.out, fresh=a.fresh, figures=False), study)
    print(f"{summary['runs']} runs, complete: {summary['complete']}")

    df = sc.read_study(a.out).to_pandas()
    units = df.attrs.get("units", {})
    print(df.head().to_string())
    cross = [c for c in df.columns if "cross_track" in c]
    print("units:", {c: units.get(c, "?") for c in cross})
    print(df[cross].describe().to_string())
    return df


if __name__ == "__main__":
    main()
