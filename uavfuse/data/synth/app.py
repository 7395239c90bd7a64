"""Hydra task of ``uavfuse data synth`` (config ``conf/data_synth.yaml``, schema ``SynthAppConfig``)."""

from pathlib import Path

from omegaconf import DictConfig

from uavfuse.data.synth.config import as_synth_config, register_configs
from uavfuse.data.synth.writer import SynthSummary, generate_dataset

register_configs()


def format_summary(summary: SynthSummary) -> str:
    """Human-readable report of a generation run."""
    what = "generated" if summary.created else "already complete (same config hash), nothing done"
    lines = [f"synthetic dataset at {summary.root}: {what} in {summary.seconds:.1f} s"]
    for split, names in summary.splits.items():
        lines.append(
            f"  {split:5s} {len(names):4d} sequences, {summary.frames[split]:6d} frames per modality"
        )
    lines.append("  presence " + ", ".join(f"{m} {p:.3f}" for m, p in summary.presence.items()))
    lines.append(
        "  attributes (sequences) " + ", ".join(f"{k} {v}" for k, v in summary.attribute_counts.items())
    )
    lines.append(f"  config_hash {summary.config_hash}")
    return "\n".join(lines)


def run(cfg: DictConfig) -> SynthSummary:
    """Generate ``cfg.synth`` into ``cfg.out`` (relative paths: to the directory uavfuse was started in)."""
    summary = generate_dataset(
        as_synth_config(cfg.synth),
        Path(cfg.out),
        overwrite=bool(cfg.overwrite),
        num_workers=int(cfg.num_workers),
    )
    print(format_summary(summary))
    return summary
