"""The root structured config: every key schema-checked at composition, each default stated once."""

import dataclasses
import re

import pytest
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf
from study_factory import CONF, compose_study, config_leaves
from study_factory import run_cli as uavfuse

from uavfuse.config import StudyConfig, TrainerConfig, check_study_config, stream_cfg, stream_group
from uavfuse.data.stream_config import StreamDataConfig, as_stream_config
from uavfuse.errors import ConfigError

GROUPS = ("data", "model", "train", "train.baseline", "trainer", "logger", "eval", "dataset", "dataset.synth",
          "bench", "report", "plan", "paths")  # fmt: skip


@pytest.mark.parametrize("experiment", ["default", "smoke", "paper", "detect_track", "detect_track_paper"])
def test_every_experiment_composes_against_the_schema(experiment):
    cfg = compose_study([f"experiment={experiment}"])
    assert set(cfg) == {f.name for f in dataclasses.fields(StudyConfig)}
    assert OmegaConf.is_struct(cfg)


@pytest.mark.parametrize("group", [*GROUPS, None])
def test_a_typo_in_any_group_fails_at_composition(group):
    key = "typo_key" if group is None else f"{group}.typo_key"
    with pytest.raises(ConfigCompositionException, match=key.replace(".", r"\.")):
        compose_study(["experiment=smoke", f"{key}=1"])


def experiment_file(tmp_path, body: str) -> str:
    """A ``typo`` experiment (on ``smoke``) in a folder of its own; the override that adds that folder
    to Hydra's search path, for ``experiment=typo``."""
    (tmp_path / "experiment").mkdir(exist_ok=True)
    header = "# @package _global_\ndefaults:\n  - smoke\n  - _self_\n"
    (tmp_path / "experiment" / "typo.yaml").write_text(header + body)
    return f"hydra.searchpath=[file://{tmp_path}]"


SCHEMA = OmegaConf.structured(StudyConfig)
TYPED_GROUPS = [k for k in SCHEMA if dataclasses.is_dataclass(OmegaConf.get_type(SCHEMA, k))]
SYNTH_KEYS = ("dataset.synth", "detect_track.reappearance")
MAPPINGS = {  # every mapping-typed key of the schema: a misspelt entry under it, and the error it must raise
    "img_size": (
        "img_size.visibel=[64,64]",
        r"img_size\.visibel: unknown modality; known: infrared, visible",
    ),
    "stream_overrides": (
        "stream_overrides.visibel.train.baseline.max_steps=3",
        r"stream_overrides\.visibel: unknown modality; known: infrared, visible",
    ),
    "degrade.corruptions": (
        "degrade.corruptions.visibel=[haze]",
        r"degrade\.corruptions\.visibel: unknown scope; known: visible, infrared, both",
    ),
    **{
        f"{synth}.attributes.tc_contrast": (
            f"{synth}.attributes.tc_contrast.midd=0.3",
            rf"{re.escape(synth)}: synth\.attributes\.tc_contrast = .* needs exactly the keys .*",
        )
        for synth in SYNTH_KEYS
    },
}
FREE_FORM = {"logger.tags"}  # MLflow tags: any name is a tag


def mapping_keys(node, prefix=""):
    for key in node:
        full, kind = f"{prefix}{key}", OmegaConf.get_type(node, key)
        if dataclasses.is_dataclass(kind):
            yield from mapping_keys(node[key], f"{full}.")
        elif kind is dict:
            yield full


def test_every_mapping_typed_key_is_checked_or_free_form_by_design():
    assert set(mapping_keys(SCHEMA)) == set(MAPPINGS) | FREE_FORM


@pytest.mark.parametrize("group", [*TYPED_GROUPS, None])
def test_a_typo_inside_an_experiment_file_fails_in_any_group(tmp_path, group):
    body = "typo_key: 1\n" if group is None else f"{group}:\n  typo_key: 1\n"
    with pytest.raises(ConfigCompositionException, match="typo_key"):
        compose_study(["experiment=typo", experiment_file(tmp_path, body)])


@pytest.mark.parametrize("key", sorted(MAPPINGS))
def test_an_unknown_name_under_a_mapping_fails_before_any_work_from_a_file_or_the_command_line(
    tmp_path, monkeypatch, capsys, key
):
    entry, message = MAPPINGS[key]
    monkeypatch.setenv("UAVFUSE_ROOT", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    body = OmegaConf.to_yaml(OmegaConf.from_dotlist([entry]))
    for overrides in (
        ("experiment=typo", experiment_file(tmp_path, body)),
        ("experiment=smoke", f"+{entry}"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            uavfuse("run", *overrides)
        assert exit_info.value.code == 1
        assert re.search(f"^uavfuse: error: {message}$", capsys.readouterr().err, re.M)
        assert not any((tmp_path / p).exists() for p in ("data", "artifacts", "mlflow.db"))


def test_defaults_are_the_dataclasses_so_a_plain_mapping_gets_the_cli_values(tmp_path):
    data = compose_study(["experiment=default"]).data
    plain = as_stream_config(dict(root=str(tmp_path)))
    for field in dataclasses.fields(StreamDataConfig):
        if field.name not in ("root", "train_crop"):  # the demo sets its own training crops
            assert data[field.name] == getattr(plain, field.name), field.name
    assert compose_study().trainer.checkpoint_every_n_steps == TrainerConfig().checkpoint_every_n_steps
    assert data.cache_dir == StreamDataConfig(root="x").cache_dir


@pytest.mark.parametrize("group", ["model", "train", "trainer"])
def test_group_files_state_only_deltas(group):
    """No option of a group restates a value of the schema's default it is merged onto."""
    base = OmegaConf.to_container(OmegaConf.structured(StudyConfig))[group]
    for path in sorted((CONF / group).glob("*.yaml")):
        raw = OmegaConf.to_container(OmegaConf.load(path)) or {}
        raw.pop("defaults", None)
        for key, value in config_leaves(raw):
            default = OmegaConf.select(OmegaConf.create(base), key)
            assert value != default, f"{path.name}: {key} = {value!r} restates the default"


def test_stream_overrides_change_one_stream_only():
    cfg = compose_study(
        ["experiment=smoke", "+stream_overrides.visible.train.baseline.max_steps=7", "data.train_crop=32"]
    )
    visible, infrared = stream_cfg(cfg, "visible"), stream_cfg(cfg, "infrared")
    assert visible.train.baseline.max_steps == 7
    assert infrared.train.baseline.max_steps == cfg.train.baseline.max_steps != 7
    assert visible.data.train_crop == infrared.data.train_crop == 32
    assert visible.data.img_size == list(cfg.img_size.visible)


def test_one_group_of_a_stream_is_that_group_of_its_whole_config():
    overrides = ["experiment=smoke", "+stream_overrides.visible.model.conf_thres=0.4"]
    cfg = compose_study([*overrides, "model.init_from=${paths.root}/yolov5s.pt"])
    for modality in ("visible", "infrared"):
        whole = OmegaConf.to_container(stream_cfg(cfg, modality).model)
        assert dataclasses.asdict(stream_group(cfg, modality, "model")) == whole
    assert stream_group(cfg, "visible", "model").conf_thres == 0.4 != cfg.model.conf_thres
    assert stream_group(cfg, "infrared", "model").init_from == f"{cfg.paths.root}/yolov5s.pt"


def test_a_stream_override_outside_data_model_train_is_refused():
    cfg = compose_study(["experiment=smoke", "+stream_overrides.infrared.seeds=[3]"])
    with pytest.raises(ConfigError, match=r"stream_overrides\.infrared\.seeds: cannot differ per stream"):
        stream_cfg(cfg, "infrared")


def test_the_detect_track_paper_experiment_is_the_appendix_on_siamcar():
    from uavfuse.studies.detect_track.trackers import stage_config

    cfg = compose_study(["experiment=detect_track_paper"])
    dt = cfg.detect_track
    assert cfg.task == "detect_track" and cfg.study == "paper" and cfg.dataset.generate is False
    assert dt.backbone == "resnet50" and list(dt.data) == ["default"]
    siamcar, gaussian, evidential = (stage_config(dt, s) for s in ("siamcar", "gaussian", "evidential"))
    assert (siamcar.epochs, siamcar.optim.decay, siamcar.optim.lrf, siamcar.backbone_from_epoch) == (
        20,
        "siamcar",
        0.1,
        10,
    )
    assert (gaussian.epochs, gaussian.optim.optimizer, gaussian.optim.lr0) == (30, "sgd_classic", 1e-4)
    assert gaussian.optim.weight_decay == 1e-4 and gaussian.optim.decay == "constant"
    assert (evidential.epochs, evidential.optim.lr0, evidential.optim.decay) == (40, 1e-4, "cosine")
    assert evidential.kl_anneal_fraction * evidential.epochs == 10  # KL annealed over the first 10 epochs
    assert siamcar.total_steps == 20 * 250
    assert compose_study(["experiment=paper"]).detect_track.backbone == "detector"  # not part of paper


@pytest.mark.parametrize(
    ("override", "message"),
    [("stats.correction=bonferroni", "stats.correction must be one of"), ("stats.alpha=1.5", "stats.alpha")],
)
def test_a_bad_statistics_setting_is_refused_before_any_work(override, message):
    with pytest.raises(ConfigError, match=message):
        check_study_config(compose_study(["experiment=smoke", override]))
    check_study_config(compose_study(["experiment=smoke", "stats.correction=bh"]))
