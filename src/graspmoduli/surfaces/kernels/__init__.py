"""GP kernels for implicit surfaces: thin plate (here) and Matérn 3/2 (gpytorch's, with the seed's defaults)."""

from graspmoduli.surfaces.kernels.radial import d2profile_weight, dprofile_over_r, matern32_kernel, radial_profile
from graspmoduli.surfaces.kernels.thin_plate import ThinPlateKernel

__all__ = ["ThinPlateKernel", "d2profile_weight", "dprofile_over_r", "matern32_kernel", "radial_profile"]
