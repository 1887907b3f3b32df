"""Implicit surfaces: GP implicit surfaces and kernels, the parametrised shape spaces (spherical harmonics,
cylindrical, revolution), shape paths, level sets and shape metrics."""

from graspmoduli.surfaces.analytic import EllipsoidSurface, SphereSurface
from graspmoduli.surfaces.base import (
    ImplicitSurface,
    hessian_by_differences,
    value_and_gradient,
    value_gradient_hessian,
)
from graspmoduli.surfaces.gp import GPImplicitSurface, fibonacci_sphere, make_kernel
from graspmoduli.surfaces.hyperparameters import HyperparameterFit, fit_exact_mll
from graspmoduli.surfaces.kernels import ThinPlateKernel, dprofile_over_r, matern32_kernel
from graspmoduli.surfaces.level_sets import LevelSet, extract_level_set, grid_points
from graspmoduli.surfaces.metrics import ShapeMetrics, chamfer_distance, fscore, shape_metrics
from graspmoduli.surfaces.paths import PathSurface, ShapePath, fit_shape_pair
from graspmoduli.surfaces.shape_spaces import (
    SHAPE_MODELS,
    CoefficientPath,
    CylindricalSurface,
    RevolutionSurface,
    SphericalHarmonicSurface,
    fit_shape_model,
    fit_shape_model_pair,
)

__all__ = [
    "SHAPE_MODELS",
    "CoefficientPath",
    "CylindricalSurface",
    "EllipsoidSurface",
    "GPImplicitSurface",
    "HyperparameterFit",
    "ImplicitSurface",
    "LevelSet",
    "PathSurface",
    "RevolutionSurface",
    "ShapeMetrics",
    "ShapePath",
    "SphereSurface",
    "SphericalHarmonicSurface",
    "ThinPlateKernel",
    "chamfer_distance",
    "dprofile_over_r",
    "extract_level_set",
    "fibonacci_sphere",
    "fit_exact_mll",
    "fit_shape_model",
    "fit_shape_model_pair",
    "fit_shape_pair",
    "fscore",
    "grid_points",
    "hessian_by_differences",
    "make_kernel",
    "matern32_kernel",
    "shape_metrics",
    "value_and_gradient",
    "value_gradient_hessian",
]
