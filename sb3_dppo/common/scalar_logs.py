"""A run's scalar logs: read from TensorBoard folders, and kept as a compact CSV that outlives them.

TensorBoard's event files of one 23 M-step run take about 50 MB, too much to keep with a checkpoint; a run's curves
are lost with them. :func:`write_scalars_csv` keeps every scalar as its mean per bin of env steps (about 0.3 MB per
run at 50k steps a bin), and :func:`read_scalars` reads such a file wherever it reads a TensorBoard folder, so a
seed's curve can be its kept CSV followed by the TensorBoard folders of its later sessions (``CSV+DIR``).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

Curves = dict[str, tuple[np.ndarray, np.ndarray]]


def _read_source(source: str, tags: set[str] | None) -> dict[str, tuple[list[int], list[float]]]:
    """{tag: (steps, values)} of one TensorBoard folder or one CSV of :func:`write_scalars_csv`, sorted by step."""
    path = Path(source)
    if path.suffix == ".csv":
        if not path.is_file():
            raise FileNotFoundError(f"no scalar log {source!r}")
        with path.open(newline="") as file:
            rows = list(csv.DictReader(file))
        columns = [name for name in (rows[0] if rows else {}) if name != "step" and (tags is None or name in tags)]
        logged = {name: ([], []) for name in columns}
        for row in rows:
            for name in columns:
                if row[name] != "":
                    logged[name][0].append(int(row["step"]))
                    logged[name][1].append(float(row[name]))
        return {name: curve for name, curve in logged.items() if curve[0]}
    if not path.is_dir():
        raise FileNotFoundError(f"no TensorBoard run folder {source!r}")
    events = EventAccumulator(source, size_guidance={"scalars": 0})
    events.Reload()
    logged = {}
    for tag in events.Tags()["scalars"]:
        if tags is None or tag in tags:
            scalars = sorted(events.Scalars(tag), key=lambda scalar: scalar.step)
            if scalars:
                logged[tag] = ([scalar.step for scalar in scalars], [scalar.value for scalar in scalars])
    return logged


def read_scalars(sources: str, tags: list[str] | None = None, max_steps: float | None = None) -> Curves:
    """{tag: (steps, values)} of one seed, up to ``max_steps`` steps if given; ``tags=None`` reads every scalar, and a
    tag with no scalars is left out.

    :param sources: a TensorBoard run folder or a ``.csv`` of :func:`write_scalars_csv`, or several joined as
        ``A+B[+...]`` in training order (a stage branched into a new folder, a session's resume): each source's
        scalars replace the earlier ones' from its own first step of that tag on. Each is read once for all tags.
    """
    wanted = None if tags is None else set(tags)
    joined: dict[str, tuple[list[int], list[float]]] = {}
    for source in sources.split("+"):
        for tag, (steps, values) in _read_source(source, wanted).items():
            earlier_steps, earlier_values = joined.get(tag, ([], []))
            kept = [i for i, step in enumerate(earlier_steps) if step < steps[0]]
            joined[tag] = ([earlier_steps[i] for i in kept] + steps, [earlier_values[i] for i in kept] + values)
    curves = {}
    for tag, (steps, values) in joined.items():
        within = [i for i, step in enumerate(steps) if max_steps is None or step <= max_steps]
        if within:
            curves[tag] = (np.array([steps[i] for i in within]), np.array([values[i] for i in within]))
    return curves


def bin_scalars(curves: Curves, bin_steps: int) -> dict[int, tuple[int, dict[str, float]]]:
    """Each tag's mean over the bins ``((k - 1) * bin_steps, k * bin_steps]`` of env steps: ``{k: (last step, {tag:
    mean})}``, with the last step logged in bin k by any tag and only the tags logged there. Binning a binned log again
    changes nothing: a bin's step lies in its own bin."""
    if bin_steps < 1:
        raise ValueError(f"bin_steps must be a positive number of env steps, got {bin_steps}")
    bins: dict[int, tuple[int, dict[str, float]]] = {}
    for tag, (steps, values) in curves.items():
        steps, values = np.asarray(steps), np.asarray(values)
        index = np.ceil(steps / bin_steps).astype(np.int64)
        for k in np.unique(index):
            in_bin = index == k
            last, means = bins.get(int(k), (0, {}))
            means[tag] = float(np.mean(values[in_bin]))
            bins[int(k)] = (max(last, int(steps[in_bin].max())), means)
    return bins


def write_scalars_csv(path: str | Path, curves: Curves, bin_steps: int = 50_000) -> int:
    """Write ``curves`` binned by :func:`bin_scalars` to a CSV with a ``step`` column and one column per tag, a row per
    bin; a row's step is the last step logged in its bin (so no curve reaches past its run). Returns the rows written.
    """
    bins = bin_scalars(curves, bin_steps)
    tags = sorted(curves)
    with Path(path).open("w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["step", *tags])
        for k in sorted(bins):
            last, means = bins[k]
            writer.writerow([last, *(f"{means[tag]:.6g}" if tag in means else "" for tag in tags)])
    return len(bins)
