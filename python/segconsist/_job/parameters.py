"""What the rooms below the job take, made from the options once at the job's door."""

from __future__ import annotations

from ..objects import ObjectsOfA
from .settings import Settings


def objects_of_a(settings: Settings) -> ObjectsOfA:
    """How the job makes the objects of A from its frames, as the options ask."""
    return ObjectsOfA(
        ignore=settings.ignore_a,
        foreground=settings.foreground_a,
        background=settings.background_a,
        components=settings.components,
        link=settings.link,
        min_size=settings.min_size,
        connectivity=settings.connectivity,
        link_min_iou=settings.link_min_iou,
        link_min_overlap=settings.link_min_overlap,
    )
