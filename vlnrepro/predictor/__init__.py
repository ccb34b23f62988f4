"""Candidate waypoint predictor (paper Sec. 4): heatmap targets, Transformer / baseline / U-Net networks,
NMS decoding, training and the Table 3 evaluation. Geometry conventions: see geometry.py."""

from vlnrepro.predictor.api import Candidate, WaypointPredictor, load_model, load_predictor, save_predictor
from vlnrepro.predictor.data import PredictorData, build_predictor_data, concat_data, rotate_views
from vlnrepro.predictor.evaluate import TABLE3_COLUMNS, evaluate_heatmaps, evaluate_predictor, node_metrics, select_threshold
from vlnrepro.predictor.geometry import (
    cell_to_polar,
    polar_to_cell,
    polar_to_world,
    sector_bins,
    view_of_angle,
    view_of_bin,
    world_to_polar,
)
from vlnrepro.predictor.models import KINDS, PredictorModelConfig, build_model, model_config_for_profile
from vlnrepro.predictor.nms import NMSConfig, Peak, nms, nms_batch
from vlnrepro.predictor.targets import TargetConfig, gaussian_heatmap, navmesh_ray_fn, node_targets, obstacle_map
from vlnrepro.predictor.train import PredictorTrainConfig, train_predictor

__all__ = [
    "Candidate", "WaypointPredictor", "load_model", "load_predictor", "save_predictor",
    "PredictorData", "build_predictor_data", "concat_data", "rotate_views",
    "TABLE3_COLUMNS", "evaluate_heatmaps", "evaluate_predictor", "node_metrics", "select_threshold",
    "cell_to_polar", "polar_to_cell", "polar_to_world", "sector_bins", "view_of_angle", "view_of_bin", "world_to_polar",
    "KINDS", "PredictorModelConfig", "build_model", "model_config_for_profile",
    "NMSConfig", "Peak", "nms", "nms_batch",
    "TargetConfig", "gaussian_heatmap", "navmesh_ray_fn", "node_targets", "obstacle_map",
    "PredictorTrainConfig", "train_predictor",
]
