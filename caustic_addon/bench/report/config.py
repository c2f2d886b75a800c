"""The report's modes and method names: what each mode runs, at which sizes and budgets."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .. import scenes as S

REPO = Path(__file__).resolve().parents[3]


OURS = "ours"


PHOTON = "photon histogram"


PHOTON_S = "photon histogram (stratified)"


MNEE = "Cycles MNEE"


PT = "Cycles path tracing"


@dataclass
class Config:
    mode: str
    size: int  #: comparison texture / Cycles image: size x size
    rays: tuple  #: our ray grids (per axis), numpy backend
    gpu_rays: tuple  #: our ray grids on the GPU hosts (llvmpipe here: slower than numpy at 1024^2)
    photons: tuple  #: photon histogram photons per axis (plain)
    strat_photons: tuple  #: stratified photon histogram photons per axis
    mnee_spp: tuple
    pt_spp: tuple
    repeats: int
    ref_m: int  #: reference photons per axis per half (start)
    ref_budget_s: float  #: seconds the reference may take per scene
    scenes: tuple = S.SCENES
    image_rays: int = 256  #: the ours run shown in the image row
    tt_scene: str = "bunny"
    tt_frames: int = 48
    tt_size: int = 64
    tt_rays: int = 128
    tt_ref_m: int = 768
    tt_max_spp: int = 4096  #: the turntable's Cycles samples per frame at most
    tt_cycles: bool = True  #: the turntable renders Cycles MNEE too (where bpy imports)
    budget_s: float = float("inf")  #: optional growth points are skipped past this total
    growth_rays: tuple = ()
    growth_rays_size: int = 256
    growth_rays_optional: tuple = (2048,)  #: rays points run only while the budget allows
    growth_tris: tuple = ()
    growth_bunny_levels: int = 2
    growth_tris_rays: int = 128
    growth_faces: tuple = ()
    curvature_args: tuple = ()
    caustics_args: tuple = ()
    radius: float = 0.02
    sun_angle_deg: float = 0.5
    extra: dict = field(default_factory=dict)


MODES = {
    "full": Config(
        "full",
        size=128,
        rays=(64, 128, 256, 512, 1024),
        gpu_rays=(64, 128, 256, 512),
        photons=(64, 128, 256, 512, 1024),
        strat_photons=(64, 128, 256, 512, 1024),
        mnee_spp=(1, 4, 16),
        pt_spp=(4, 16, 64),
        repeats=3,
        ref_m=2048,
        ref_budget_s=100.0,
        budget_s=840.0,
        tt_frames=48,
        tt_ref_m=384,
        growth_rays=(64, 128, 256, 512, 1024, 2048),
        growth_tris=(1000, 4000, 16000, 64000),
        growth_bunny_levels=2,
        growth_faces=(10000, 40000, 160000, 640000, 1000000),
        curvature_args=("--gpu", "--repeat", "3"),
        caustics_args=("--quick",),
    ),
    "quick": Config(
        "quick",
        size=64,
        rays=(64, 128, 256),
        gpu_rays=(64, 128, 256),
        photons=(64, 128, 256, 512),
        strat_photons=(64, 128, 256, 512),
        mnee_spp=(1, 4, 16),
        pt_spp=(4, 16),
        repeats=2,
        ref_m=1024,
        ref_budget_s=30.0,
        image_rays=128,
        tt_frames=6,
        tt_size=32,
        tt_rays=64,
        tt_ref_m=384,
        growth_rays=(64, 128, 256, 512),
        growth_tris=(1000, 4000, 16000, 64000),
        growth_bunny_levels=0,
        growth_tris_rays=64,
        growth_faces=(10000, 40000, 160000),
        curvature_args=("--quick", "--gpu"),
        caustics_args=("--quick",),
        budget_s=170.0,
    ),
    "tiny": Config(
        "tiny",
        size=16,
        rays=(16, 32),
        gpu_rays=(16, 32),
        photons=(32, 64),
        strat_photons=(32, 64),
        mnee_spp=(1,),
        pt_spp=(1,),
        repeats=1,
        ref_m=128,
        ref_budget_s=0.0,
        scenes=("sphere-point",),
        image_rays=32,
        tt_scene="sphere-point",
        tt_frames=3,
        tt_size=16,
        tt_rays=16,
        tt_ref_m=64,
        tt_max_spp=16,
        growth_rays=(16, 32),
        growth_rays_size=32,
        growth_tris=(500, 1000),
        growth_bunny_levels=-1,
        growth_tris_rays=16,
        growth_faces=(2000, 4000),
        curvature_args=("--quick", "--repeat", "1"),
        caustics_args=None,
    ),
}
