"""The obstacle classes, in class-id order: the one place to extend them.

Ids are the daemon's class ids; the daemon's detector config names them in
the same order.
"""

CLASSES: tuple[str, ...] = (
    "person",
    "bicycle",
    "car",
    "motorcycle",
    "bus",
    "truck",
    "bird",
)
