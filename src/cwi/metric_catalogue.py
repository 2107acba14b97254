"""The metric catalogue: every summary metric's name, unit, label, direction and kind, in one place
read by `cwi eval` (its table), `cwi compare` (tables, chart) and `cwi sim2sim` (its summary's
`metrics`). Standard library only, so deploy code can read it without the evaluation stack.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass


@dataclass(frozen=True)
class MetricInfo:
  """What a summary metric is: its unit, its short label, which way is better, whether it measures
  locomotion (command tracking of the base), and one line on what it is."""

  name: str
  unit: str
  label: str
  description: str
  higher_is_better: bool = False
  locomotion: bool = False


CATALOGUE: dict[str, MetricInfo] = {
  m.name: m
  for m in (
    MetricInfo("SR", "%", "SR", "episodes balanced with mean key-body error < 0.5 m", True),
    MetricInfo("p_err_mm", "mm", "p_err", "position error of the upper key bodies"),
    MetricInfo("R_err_rad", "rad", "R_err", "orientation error of the upper key bodies"),
    MetricInfo("p_ee_mm", "mm", "p_ee", "position error of the two hands"),
    MetricInfo("R_ee_rad", "rad", "R_ee", "orientation error of the two hands"),
    MetricInfo("v_err", "m/s", "v_err", "planar base velocity error", locomotion=True),
    MetricInfo("omega_err", "rad/s", "omega_err", "yaw rate error", locomotion=True),
    MetricInfo("h_err_mm", "mm", "h_err", "base height error", locomotion=True),
    MetricInfo("q_ddot_p95", "rad/s^2", "q_ddot_p95", "95th percentile of |joint acceleration|"),
    MetricInfo("d_dtw", "rad", "d_dtw", "relaxed-DTW distance of the legs to the curated clips"),
    MetricInfo("alive_s", "s", "t_alive", "mean time an episode runs (to a fall or its end)", True),
  )
}
"""The summary metrics (`summarize`'s keys), in the order tables show them."""


def format_metrics(values: Mapping[str, float | None]) -> str:
  """`label value unit` of each catalogued metric in `values`, in catalogue order."""
  parts = []
  for name, info in CATALOGUE.items():
    value = values.get(name)
    if value is not None:
      parts.append(f"{info.label} {value:.4g} {info.unit}")
  return ", ".join(parts)
