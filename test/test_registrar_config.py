"""RegistrarConfig: the one place of the runtime's defaults, its YAML round trip and its one-line errors."""
import pytest

from ptt_ros import Registrar, RegistrarConfig
from ptt_ros.errors import UserError


def test_a_yaml_round_trip_keeps_every_setting(tmp_path):
    config = RegistrarConfig().with_values({'search.headings': 5, 'refine': 'none', 'voxel_size': 0.4,
                                            'landmarks.reaches': [30, 50], 'local.stages': [2]})
    path = tmp_path / 'registrar.yaml'
    config.to_yaml(path)
    again = RegistrarConfig.from_yaml(path)
    assert again == config
    assert again.search.headings == 5 and again.refine.method == 'none' and again.preprocess.voxel_size == 0.4
    assert again.landmarks.reaches == (30.0, 50.0) and again.local.stages == (2,)


def test_from_pretrained_keywords_land_in_the_config():
    registrar = Registrar.from_pretrained(device='cpu', refine='none', headings=3, min_confidence=0.4,
                                          landmark_min=7, threads=1, fine_iterations=None)
    config = registrar.config
    assert (config.refine.method, config.search.headings, config.gates.min_confidence) == ('none', 3, 0.4)
    assert config.landmarks.min_points == 7 and config.network.threads == config.refine.threads == 1
    assert registrar.fine_iterations == registrar.model.cfg.fine_iterations   # -1: the weights' own without GICP
    assert registrar.configured(refine='gicp').fine_iterations == 0           # and none with GICP
    assert registrar.configured(headings=1).model is registrar.model


def test_the_grid_scale_moves_the_backbone_grids_and_keeps_the_parameters():
    registrar = Registrar.from_pretrained(device='cpu', refine='none', **{'network.grid_scale': 1.0})
    trained = registrar.model.cfg.backbone.first_voxel
    assert Registrar.from_pretrained(device='cpu').model.cfg.backbone.first_voxel == pytest.approx(
        trained * RegistrarConfig().network.grid_scale)
    finer = registrar.configured(**{'network.grid_scale': 0.5})
    assert finer.model.cfg.backbone.first_voxel == pytest.approx(trained * 0.5)
    assert finer.score.radius == pytest.approx(registrar.score.radius * 0.5)
    assert registrar.model.cfg.backbone.first_voxel == trained            # the shared model is not changed
    assert next(finer.model.parameters()) is next(registrar.model.parameters())
    # a scale is of the trained grid, however often the registrar is configured again
    again = finer.configured(**{'network.grid_scale': 1.0})
    assert again.model.cfg.backbone.first_voxel == trained
    assert finer.configured(headings=1).model is finer.model


def test_a_list_setting_takes_a_list_a_comma_separated_text_or_one_value():
    config = RegistrarConfig().with_values({'search.hypotheses': 'local, bev', 'refine.distances': '3,0.5',
                                            'refine.prior_distances': 1, 'local.stages': [2, 3.0]})
    assert config.search.hypotheses == ('local', 'bev')
    assert config.refine.distances == (3.0, 0.5) and config.refine.prior_distances == (1.0,)
    assert config.local.stages == (2, 3) and all(type(s) is int for s in config.local.stages)


@pytest.mark.parametrize('values, words', [
    ({'refine.method': 'icp'}, "refine.method: 'icp' is not one of gicp, none"),
    ({'search.retry_starts': 0}, 'search.retry_starts: 0 must be >= 1'),
    ({'preprocess.min_range': 5.0, 'preprocess.max_range': 2.0}, 'must be below'),
    ({'gates.nonsense': 1.0}, "unknown registrar setting 'gates.nonsense'"),
    ({'refine.distances': []}, 'need at least one positive distance'),
    ({'refine.prior_distances': [0.0]}, 'refine.prior_distances: need at least one positive distance'),
    ({'local.stages': '2.5'}, 'local.stages: expected a list of integers'),
    ({'refine.distances': 'wide,fine'}, 'refine.distances: expected a list of numbers'),
    ({'search.hypotheses': 'local,nonsense'}, "search.hypotheses: 'nonsense' is not one of"),
])
def test_bad_settings_are_one_line_errors(values, words):
    with pytest.raises(UserError) as error:
        RegistrarConfig().with_values(values)
    assert words in str(error.value) and '\n' not in str(error.value)


def test_a_bad_file_is_a_one_line_error(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('search: {headings: 2}\nsurch: {}\n')
    with pytest.raises(UserError, match="unknown registrar config section 'surch'"):
        RegistrarConfig.from_yaml(path)
    with pytest.raises(UserError, match='cannot read'):
        RegistrarConfig.from_yaml(tmp_path / 'missing.yaml')
