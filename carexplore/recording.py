"""Compatibility alias of `carexplore.app.recording`, so that the README's
`carexplore.recording.read_scalars` / `read_maps` keep working. New code imports
`carexplore.app.recording` (the only module that imports rerun)."""

from carexplore.app.recording import (  # noqa: F401
    Recorder,
    blueprint,
    pad_strips,
    probability_image,
    read_maps,
    read_scalars,
)
