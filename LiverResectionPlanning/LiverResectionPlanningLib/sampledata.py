"""The phantom case offered in Slicer's Sample Data module.

Slicer's ``SampleDataLogic.registerCustomSampleDataSource`` takes a ``customDownloader``: the
Sample Data button then calls ``customDownloader(source)`` instead of downloading (Slicer's
own SampleData self-test checks that path). The phantom is generated, not downloaded, so the
downloader builds it in the scene; ``uris`` and ``fileNames`` only name it.
"""

from __future__ import annotations

import logging

__all__ = ["SAMPLE_NAME", "register_sample_data", "load_phantom"]

log = logging.getLogger(__name__)

SAMPLE_NAME = "LiverPhantom"


def load_phantom(source=None, *, scene=None) -> dict:
    """Build the phantom case (ellipsoid liver, one tumour, two vessels; exact volumes) in the
    scene; ``source`` is the Sample Data entry that asked for it (unused)."""
    import slicer

    from liverplan.cases.phantom import ellipsoid_case

    from .inputs import add_case

    return add_case(scene or slicer.mrmlScene, ellipsoid_case(resolution=128), name="Phantom")


def register_sample_data(thumbnail_path=None) -> bool:
    """Register the phantom with Slicer's Sample Data module (inside Slicer); False without it."""
    try:
        import SampleData
    except ImportError:  # not in Slicer, or the SampleData module is disabled
        log.info("no Sample Data module: the phantom is offered by the module's button only")
        return False
    SampleData.SampleDataLogic.registerCustomSampleDataSource(
        category="Liver Resection Planning",
        sampleName=SAMPLE_NAME,
        uris=["generated:liver-phantom"],
        fileNames=["LiverPhantom.generated"],
        nodeNames=["Phantom liver"],
        thumbnailFileName=thumbnail_path,
        customDownloader=load_phantom,
    )
    return True
