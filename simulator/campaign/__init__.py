"""Campaigns: many frames of one scene rendered into a folder, deterministic, resumable, parallel.

``run_campaign(render_frame, n_frames, out_dir, scene_hash=..., seed=...)`` writes
``out_dir/frame_XXXXXX.exr`` and ``out_dir/manifest.json``; ``frame_rng(seed, i)`` is the only source of
randomness a renderer may use for frame ``i``.  ``simulator.campaign.cluster.dask_executor`` spreads a
campaign over Dask.
"""
from simulator.campaign.engine import CampaignSummary, render_and_write, run_campaign, verify_campaign
from simulator.campaign.lease import CampaignLockedError, LeaseLostError
from simulator.campaign.manifest import (
    MANIFEST_NAME,
    CampaignIdentity,
    CampaignMismatchError,
    ForeignFileError,
    FrameRecord,
    Manifest,
    frame_name,
)
from simulator.campaign.rng import frame_rng

__all__ = [
    "MANIFEST_NAME",
    "CampaignIdentity",
    "CampaignLockedError",
    "CampaignMismatchError",
    "CampaignSummary",
    "ForeignFileError",
    "FrameRecord",
    "LeaseLostError",
    "Manifest",
    "frame_name",
    "frame_rng",
    "render_and_write",
    "run_campaign",
    "verify_campaign",
]
