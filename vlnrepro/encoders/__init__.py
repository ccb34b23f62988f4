"""Frozen encoders: ImageNet RGB (EfficientNet-Lite0), pretrained free-space depth ResNet, panorama features + cache."""

from vlnrepro.encoders.depth import DepthEncoder, DepthEncoderConfig, load_depth_encoder, make_depth_encoder
from vlnrepro.encoders.depth_pretrain import DepthPretrainConfig, pretrain_depth_encoder
from vlnrepro.encoders.features import FeatureCache, PanoramaEncoder, UncachedFeatureCache, cached_panorama_features, quantize_pose
from vlnrepro.encoders.rgb import RGB_FEATURE_DIM, RGBEncoder, RGBEncoderConfig

__all__ = [
    "DepthEncoder",
    "DepthEncoderConfig",
    "DepthPretrainConfig",
    "FeatureCache",
    "PanoramaEncoder",
    "RGBEncoder",
    "RGBEncoderConfig",
    "RGB_FEATURE_DIM",
    "UncachedFeatureCache",
    "cached_panorama_features",
    "load_depth_encoder",
    "make_depth_encoder",
    "pretrain_depth_encoder",
    "quantize_pose",
]
