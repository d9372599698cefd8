"""GeoDexGrasp (CVPR 2026): SIM(3)-equivariant features, IPDF wrist rotation, shape-guided diffusion."""

from equigrasp.methods.geodexgrasp.config import GeoDexGraspConfig
from equigrasp.methods.geodexgrasp.model import GeoDexGrasp
from equigrasp.methods.geodexgrasp.train import add_arguments, train_command
from equigrasp.methods.registry import MethodSpec

TINY = {"num_points": 256, "denoiser_points": 128, "hand_points": 64,
        "encoder": {"vn": {"latent_dim": 8, "out_dim": 16, "num_layers": 1, "num_heads": 2, "knn": 8}, "min_points": 16},
        "ipdf": {"hidden_sizes": [32, 32], "num_queries": 64, "grid_level": 1, "mix_channels": 8},
        "denoiser": {"width": 32, "heads": 2, "layers": 1,
                     "encoder": {"num_tokens": 16, "k": 8, "width": 32, "layers": 0, "heads": 2}}}

SPEC = MethodSpec(name="geodexgrasp", summary="GeoDexGrasp: SIM(3) features, IPDF wrist rotation, diffusion",
                  model=GeoDexGrasp, config=GeoDexGraspConfig, train=train_command, add_arguments=add_arguments,
                  tiny=TINY)

__all__ = ["GeoDexGrasp", "GeoDexGraspConfig", "SPEC"]
