"""Objects of A: connected components of a foreground mask, and ids that persist over frames.

:func:`label_components` numbers the components of one mask; :class:`ComponentLinker` (and its
streaming form :func:`link_components`) matches each frame's components to the previous frame's
objects by overlap, so that an object keeps its id while it moves. :class:`ObjectsOfA` is what
:func:`segconsist.compare` runs on every frame of A: A as read, its components, or those linked,
with the ignored pixels marked so that the kernel leaves them out. The public names are also
importable from :mod:`segconsist.io`, where they were first documented.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import numpy as np

from ._shared.arrays import held_labels, is_any
from .tables import overlap

#: The least IoU with which a component continues an object of the previous frame.
LINK_MIN_IOU = 0.1

__all__ = ["ComponentLinker", "ObjectsOfA", "label_components", "link_components"]

#: With components or linking, pixels of A holding an ignored value get this label, which the
#: kernel then leaves out of every count.
IGNORED = np.uint32(np.iinfo(np.uint32).max)


def label_components(mask: np.ndarray, *, min_size: int = 0, connectivity: int = 2) -> np.ndarray:
    """Label the connected components of a foreground mask.

    Parameters
    ----------
    mask : ndarray
        Foreground where non-zero (or True); any number of dimensions.
    min_size : int, default 0
        Components of fewer pixels are dropped (become background).
    connectivity : int, default 2
        Neighbours are pixels at most this many orthogonal steps apart: in 2-D, 1 is
        4-connectivity and 2 is 8-connectivity.

    Returns
    -------
    ndarray of uint32
        Components numbered 1, 2, ... in raster order of their first pixel; 0 is background.

    Examples
    --------
    >>> label_components(np.array([[1, 0, 0], [0, 1, 0], [0, 0, 0]]), connectivity=1).tolist()
    [[1, 0, 0], [0, 2, 0], [0, 0, 0]]
    """
    labels, _, renumber = _components_and_renumbering(mask, min_size, connectivity)
    return labels.astype(np.uint32) if renumber is None else renumber[labels]


def _components_and_renumbering(mask: np.ndarray, min_size: int, connectivity: int):
    """The components of ``mask`` as scipy numbers them (int32), their count, and the table
    (uint32, by component) that drops those under ``min_size`` and numbers the rest 1..k in
    raster order, or None when none is dropped: apart, so that a caller mapping components to
    other ids reads the frame once (one table lookup) rather than twice."""
    from scipy import ndimage

    mask = np.asarray(mask)
    if not 1 <= connectivity <= max(mask.ndim, 1):
        raise ValueError(f"connectivity={connectivity}: expected 1 to {mask.ndim}")
    structure = ndimage.generate_binary_structure(mask.ndim, connectivity)
    labels = np.empty(mask.shape, dtype=np.int32)
    count = ndimage.label(mask != 0, structure=structure, output=labels)
    if min_size > 0 and count:
        sizes = np.bincount(labels.ravel(), minlength=count + 1)
        keep = sizes >= min_size
        keep[0] = False
        return labels, count, np.where(keep, np.cumsum(keep), 0).astype(np.uint32)
    return labels, count, None


def pair_table(previous: np.ndarray, current: np.ndarray):
    """Overlapping (previous, current) label pairs, background 0 excluded on both sides.

    Returns labels of each pair, their intersections and the two labels' full areas.
    """
    table = overlap(previous, current)
    keep = (table.pairs_a != 0) & (table.pairs_b != 0)
    return (
        np.asarray(table.pairs_a[keep], dtype=np.int64),
        np.asarray(table.pairs_b[keep], dtype=np.int64),
        np.asarray(table.intersections[keep], dtype=np.int64),
        np.asarray(table.pair_areas_a()[keep], dtype=np.int64),
        np.asarray(table.pair_areas_b()[keep], dtype=np.int64),
    )


class ComponentLinker:
    """Give connected components persistent ids over frames, one frame at a time.

    Each frame's components are matched to the previous frame's objects by overlap; a matched
    component keeps its object's id, an unmatched one gets a new id (never reused).

    Parameters
    ----------
    min_iou : float, default 0.1
        A component and a previous object can match only if their intersection over union is
        at least this.
    min_overlap : float, default 0.0
        ... and their intersection covers at least this fraction of the smaller of the two.
        ``min_iou=0, min_overlap=0.5`` matches by containment, which keeps ids through large
        changes of size.
    labelled : bool, default False
        False: frames are foreground masks (non-zero is foreground), labelled with
        :func:`label_components`. True: frames already hold one label per component (0 is
        background), e.g. a per-frame instance segmentation.
    min_size, connectivity : int
        Passed to :func:`label_components` (``min_size`` also applies when ``labelled``).
    first_id : int, default 1
        The id given to the first object.

    Notes
    -----
    Matching is greedy, one-to-one, on the candidate pairs sorted by IoU (highest first);
    ties go to the larger intersection, then the lower previous id (the older object), then
    the component whose first pixel comes first in raster order. So:

    - an object that moves keeps its id while consecutive masks overlap enough;
    - a split: the part that overlaps the object best keeps the id, the others get new ids;
    - a merge: the merged component takes the id of the object it overlaps best (usually the
      larger one); the other object's id ends;
    - an object that disappears ends its id; if it comes back it gets a new one. Only the
      previous frame is looked at, so frame numbers with gaps are linked across the gap.

    Examples
    --------
    >>> linker = ComponentLinker()
    >>> frame = np.array([[1, 1, 0, 1, 1, 0, 0]], bool)
    >>> linker(frame).tolist()
    [[1, 1, 0, 2, 2, 0, 0]]
    >>> linker(np.roll(frame, 1)).tolist()  # both move one pixel right
    [[0, 1, 1, 0, 2, 2, 0]]
    """

    def __init__(
        self,
        *,
        min_iou: float = LINK_MIN_IOU,
        min_overlap: float = 0.0,
        labelled: bool = False,
        min_size: int = 0,
        connectivity: int = 2,
        first_id: int = 1,
    ):
        if not 0 <= min_iou <= 1 or not 0 <= min_overlap <= 1:
            raise ValueError(
                f"min_iou={min_iou}, min_overlap={min_overlap}: expected values in [0, 1]"
            )
        if first_id < 1:
            raise ValueError(f"first_id={first_id}: ids start at 1 or more (0 is background)")
        self.min_iou = float(min_iou)
        self.min_overlap = float(min_overlap)
        self.labelled = bool(labelled)
        self.min_size = int(min_size)
        self.connectivity = int(connectivity)
        self.next_id = int(first_id)
        self._previous: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the previous frame (ids keep counting up)."""
        self._previous = None

    def state(self) -> dict:
        """What the linker remembers, to save and :meth:`restore` (e.g. to resume a run).

        Returns
        -------
        dict
            ``"previous"``: the last linked frame (uint32) or None; ``"next_id"``: int.
        """
        previous = None if self._previous is None else self._previous.copy()
        return {"previous": previous, "next_id": self.next_id}

    def restore(self, state: dict) -> None:
        """Continue from a :meth:`state`, as if the frames before had just been linked."""
        previous = state.get("previous")
        self._previous = None if previous is None else np.asarray(previous, dtype=np.uint32)
        self.next_id = int(state["next_id"])

    def _components(self, frame: np.ndarray) -> np.ndarray:
        frame = np.asarray(frame)
        if not self.labelled:
            return label_components(frame, min_size=self.min_size, connectivity=self.connectivity)
        if frame.dtype.kind not in "biu":
            raise TypeError(f"labelled frames must be integer, not {frame.dtype}")
        values, compact = np.unique(frame, return_inverse=True)
        compact = compact.reshape(frame.shape)
        if values[0] != 0:
            compact = compact + 1  # no background present: every value is a component
        components = compact.astype(np.uint32)
        if self.min_size > 0:
            sizes = np.bincount(components.ravel())
            keep = sizes >= self.min_size
            keep[0] = False
            components = np.where(keep, np.cumsum(keep), 0).astype(np.uint32)[components]
        return components

    def __call__(self, frame: np.ndarray) -> np.ndarray:
        """Link one frame; returns its objects as persistent ids (uint32, 0 background)."""
        components = self._components(frame)
        count = int(components.max()) if components.size else 0
        ids = np.zeros(count + 1, dtype=np.uint32)
        if self._previous is not None and count:
            if self._previous.shape != components.shape:
                raise ValueError(
                    f"frame shape {components.shape} differs from the previous frame's "
                    f"{self._previous.shape}"
                )
            self._match(self._previous, components, ids)
        for component in range(1, count + 1):
            if ids[component] == 0:
                ids[component] = self.next_id
                self.next_id += 1
        linked = ids[components]
        self._previous = linked
        return linked

    def _match(self, previous: np.ndarray, components: np.ndarray, ids: np.ndarray) -> None:
        pairs_previous, pairs_current, inter, area_previous, area_current = pair_table(
            previous, components
        )
        union = area_previous + area_current - inter
        iou = inter / union
        cover = inter / np.minimum(area_previous, area_current)
        candidate = (iou >= self.min_iou) & (cover >= self.min_overlap) & (inter > 0)
        pairs_previous, pairs_current = pairs_previous[candidate], pairs_current[candidate]
        iou, inter = iou[candidate], inter[candidate]
        # lexsort sorts by the last key first: IoU desc, intersection desc, old id, component.
        ranking = np.lexsort((pairs_current, pairs_previous, -inter, -iou))
        taken: set = set()
        for index in ranking:
            component, object_id = int(pairs_current[index]), int(pairs_previous[index])
            if ids[component] == 0 and object_id not in taken:
                ids[component] = object_id
                taken.add(object_id)


def link_components(frames: Iterable[np.ndarray], **options: Any) -> Iterator[np.ndarray]:
    """Link components over a stream of frames into persistent object ids.

    Parameters
    ----------
    frames : iterable of ndarray
        Foreground masks (or, with ``labelled=True``, per-frame component labels) in frame
        order; consumed lazily.
    **options
        Keyword-only options of :class:`ComponentLinker` (``min_iou``, ``min_overlap``,
        ``labelled``, ``min_size``, ``connectivity``, ``first_id``).

    Yields
    ------
    ndarray of uint32
        Each frame's objects labelled by persistent id, 0 background.

    See Also
    --------
    ComponentLinker : the matching rule, ties, splits and merges.

    Examples
    --------
    >>> masks = [np.array([[1, 1, 0, 0]]), np.array([[0, 1, 1, 0]]), np.array([[1, 0, 0, 1]])]
    >>> [linked.tolist() for linked in link_components(masks)]
    [[[1, 1, 0, 0]], [[0, 1, 1, 0]], [[2, 0, 0, 3]]]
    """
    linker = ComponentLinker(**options)
    for frame in frames:
        yield linker(frame)


class ObjectsOfA:
    """Turns a frame of A as read into the object labels that are compared.

    Parameters
    ----------
    ignore : sequence of int
        Values of A whose pixels take part in no count.
    foreground : sequence of int
        With ``components``: the values of A that are foreground (empty: every value but the
        background and the ignored ones).
    background : int
        The value of A that is no object.
    components : bool
        A is a foreground mask; its connected components are the objects.
    link : bool
        Give the objects (the components, or A's per-frame labels) persistent ids over frames.
    min_size, connectivity : int
        Passed to :func:`label_components` (and to the linker).
    link_min_iou, link_min_overlap : float
        Passed to :class:`ComponentLinker` as ``min_iou`` and ``min_overlap``.

    Notes
    -----
    ``labels``: A as read. ``components``: the connected components of A's foreground.
    ``link-*``: those components (or A's per-frame labels) linked over frames into persistent
    ids. Pixels to ignore get the label :data:`IGNORED`, which the kernel leaves out. In the link
    modes each frame also gives a small mapping (component key -> object id) from which
    :meth:`replay` rebuilds the frame's objects later without running the linker again.
    """

    def __init__(
        self,
        *,
        ignore: Sequence[int] = (),
        foreground: Sequence[int] = (),
        background: int = 0,
        components: bool = False,
        link: bool = False,
        min_size: int = 0,
        connectivity: int = 2,
        link_min_iou: float = LINK_MIN_IOU,
        link_min_overlap: float = 0.0,
    ):
        if link:
            self.mode = "link-components" if components else "link-labels"
        else:
            self.mode = "components" if components else "labels"
        # Python ints: an ignored uint64 label may lie past int64 (2**63 and more).
        self.ignore = tuple(int(value) for value in ignore)
        self.foreground = np.array(foreground, dtype=np.int64)
        self.background = background
        self.min_size = min_size
        self.connectivity = connectivity
        self.linker = None
        if link:
            self.linker = ComponentLinker(
                min_iou=link_min_iou,
                min_overlap=link_min_overlap,
                labelled=not components,
                min_size=min_size,
                connectivity=connectivity,
            )

    @property
    def background_label(self) -> int:
        return self.background if self.mode == "labels" else 0

    @property
    def ignore_labels(self) -> list[int]:
        return [int(v) for v in self.ignore] if self.mode == "labels" else [int(IGNORED)]

    def _ignored(self, raw: np.ndarray) -> np.ndarray | None:
        held = held_labels(raw, self.ignore)
        return is_any(raw, held) if held else None

    def _foreground(self, raw: np.ndarray, ignored: np.ndarray | None) -> np.ndarray:
        if self.foreground.size:
            if raw.dtype.kind in "iu":
                return is_any(raw, held_labels(raw, self.foreground.tolist()))
            return np.isin(raw, self.foreground)
        foreground = raw != self.background
        if ignored is not None:
            foreground &= ~ignored
        return foreground

    def _instances(self, raw: np.ndarray, ignored: np.ndarray | None) -> np.ndarray:
        # per-frame labels for the linker: 0 is background (the linker's convention)
        keep = raw != self.background
        if ignored is not None:
            keep &= ~ignored
        return np.where(keep, raw, 0)

    def _components(self, foreground: np.ndarray) -> np.ndarray:
        return label_components(foreground, min_size=self.min_size, connectivity=self.connectivity)

    @staticmethod
    def _mark_ignored(
        objects: np.ndarray, ignored: np.ndarray | None, *, fresh: bool = False
    ) -> np.ndarray:
        """``objects`` with the ignored pixels IGNORED: a copy, unless ``fresh`` (an array
        made for this call, which nothing else holds)."""
        if ignored is not None and ignored.any():
            objects = objects.astype(np.uint32, copy=not fresh)
            objects[ignored] = IGNORED
        return objects

    def __call__(self, raw: np.ndarray):
        """Objects of one frame, and its (keys, ids) mapping in the link modes (else None)."""
        if self.mode == "labels":
            return raw, None
        ignored = self._ignored(raw)
        if self.mode == "components":
            components = self._components(self._foreground(raw, ignored))
            return self._mark_ignored(components, ignored), None
        if self.mode == "link-components":
            foreground = self._foreground(raw, ignored)
            linked = self.linker(foreground)
            # The linker numbers components as label_components does; recover which id each got.
            components = self._components(foreground)
            ids = np.zeros(int(components.max(initial=0)) + 1, dtype=np.int64)
            ids[components.ravel()] = linked.ravel()
            keys = np.arange(1, ids.size, dtype=np.int64)
            return self._mark_ignored(linked, ignored), (keys, ids[1:])
        instances = self._instances(raw, ignored)
        linked = self.linker(instances)
        keys, first = np.unique(instances.ravel(), return_index=True)
        ids = linked.ravel()[first].astype(np.int64)
        keep = keys != 0
        # keys keep A's dtype: a uint64 label above 2**63 - 1 has no int64 form
        return self._mark_ignored(linked, ignored), (keys[keep], ids[keep])

    def objects(self, raw: np.ndarray) -> np.ndarray:
        """A frame's objects without the link mapping (a plain function of the frame for the
        distributed runner, which never links)."""
        return self(raw)[0]

    def replay(self, raw: np.ndarray, keys: np.ndarray | None, ids: np.ndarray | None):
        """A frame's objects from its raw labels and the mapping stored when it was linked."""
        if self.mode in ("labels", "components"):
            return self(raw)[0]
        ignored = self._ignored(raw)
        if self.mode == "link-components":
            components, count, renumber = _components_and_renumbering(
                self._foreground(raw, ignored), self.min_size, self.connectivity
            )
            if renumber is None:
                renumber = np.arange(count + 1, dtype=np.uint32)
            table = np.zeros(int(renumber.max(initial=0)) + 1, dtype=np.uint32)
            table[keys] = ids
            # stored ids by component as scipy numbers them: one lookup on the frame
            return self._mark_ignored(table[renumber].take(components), ignored, fresh=True)
        instances = self._instances(raw, ignored)
        position = np.clip(np.searchsorted(keys, instances), 0, max(len(keys) - 1, 0))
        found = (instances != 0) & (keys[position] == instances) if len(keys) else instances != 0
        objects = np.where(found, ids[position] if len(keys) else 0, 0).astype(np.uint32)
        return self._mark_ignored(objects, ignored, fresh=True)

    def state(self) -> dict[str, np.ndarray]:
        """The linker's state as the arrays a chunk stores (empty when not linking)."""
        if self.linker is None:
            return {}
        state = self.linker.state()
        if state["previous"] is None:
            return {}
        return {
            "linker_previous": state["previous"],
            "linker_next_id": np.array(state["next_id"], dtype=np.int64),
        }

    def restore(self, state: dict[str, np.ndarray]) -> None:
        """Continue linking from a chunk's stored :meth:`state`."""
        if self.linker is None:
            return
        if "linker_previous" in state:
            self.linker.restore(
                {"previous": state["linker_previous"], "next_id": int(state["linker_next_id"])}
            )
        else:
            self.linker.reset()
