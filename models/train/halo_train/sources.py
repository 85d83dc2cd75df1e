"""The real, unlabelled material the dataset is made from, and its split.

Every source is a file of an installed Debian package (`apt-get install
opencv-doc stellarium-data darknet python3-skimage`).  The held-out test split
is by source: the Grossmugl landscape (the one the shipped recording
`sim-5cam.mcap` is rendered from), the last stretch of `vtest.avi`, and the two
darknet photos the shipped recording's billboards are cut from never reach
training, so the shipped recording is a scene the student has not seen.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

OPENCV = Path("/usr/share/doc/opencv-doc/examples/data")
DARKNET = Path("/usr/share/darknet/data")
SKIMAGE = Path("/usr/lib/python3/dist-packages/skimage/data")
STELLARIUM = Path("/usr/share/stellarium/landscapes")

LICENCES = {
    "opencv-doc": "BSD-3-Clause (OpenCV sample data; /usr/share/doc/opencv-doc/copyright)",
    "darknet": "MIT option of GPL-3.0+ / MIT / WTFPL (/usr/share/doc/darknet/copyright)",
    "python3-skimage": "public domain or CC0 sample images (skimage/data/README.txt)",
    "stellarium-data": "GPL-2+ (/usr/share/doc/stellarium-data/copyright)",
}

VIDEO = OPENCV / "vtest.avi"
VIDEO_FRAMES = 795
# Frame ranges of vtest.avi (end exclusive).  The gap keeps near-duplicate
# neighbouring frames out of the test stretch.
VIDEO_TRAIN = range(0, 560, 4)
VIDEO_TEST = range(640, VIDEO_FRAMES, 5)


@dataclass(frozen=True)
class Photo:
    package: str
    path: Path
    split: str  # "train" or "test"


def _photos(package: str, root: Path, names: list[str], split: str = "train") -> list[Photo]:
    return [Photo(package, root / n, split) for n in names]


PHOTOS: list[Photo] = (
    _photos("darknet", DARKNET, ["eagle.jpg", "giraffe.jpg", "horses.jpg", "kite.jpg", "scream.jpg"])
    + _photos("darknet", DARKNET, ["person.jpg", "dog.jpg"], split="test")
    + _photos(
        "opencv-doc",
        OPENCV,
        [
            "messi5.jpg",
            "basketball1.png",
            "basketball2.png",
            "licenseplate_motion.jpg",
            "home.jpg",
            "building.jpg",
            "leuvenA.jpg",
            "leuvenB.jpg",
            "aero1.jpg",
            "aero3.jpg",
            "stuff.jpg",
            "butterfly.jpg",
        ],
    )
    + _photos(
        "python3-skimage",
        SKIMAGE,
        [
            "astronaut.png",
            "camera.png",
            "coffee.png",
            "chelsea.png",
            "motorcycle_left.png",
            "motorcycle_right.png",
            "rocket.jpg",
            "horse.png",
            "hubble_deep_field.jpg",
        ],
    )
)


@dataclass(frozen=True)
class Landscape:
    """A Stellarium 360° landscape: one equirectangular photo (`spherical`)
    or side panels laid round the horizon (`old_style`), covering elevations
    top_deg .. bottom_deg."""

    name: str
    split: str
    files: tuple[str, ...]
    top_deg: float
    bottom_deg: float


LANDSCAPES: list[Landscape] = [
    Landscape("grossmugl", "test", ("grossmugl_leeberg_crop11.25_2048.png",), 11.25, -90.0),
    # old_style: decor_alt_angle + decor_angle_shift is the top, the shift the bottom.
    Landscape("garching", "train", tuple(f"garching-gl{i}.png" for i in range(1, 5)), 3.0, -60.0),
    Landscape("guereins", "train", tuple(f"guereins{i}.png" for i in (4, 5, 6, 7, 8, 1, 2, 3)), 18.6, -21.4),
    Landscape("hurricane", "train", tuple(f"hurricane{i}.png" for i in (5, 6, 7, 8, 1, 2, 3, 4)), 58.0, -17.0),
    Landscape("ocean", "train", tuple(f"ocean{i}.png" for i in range(1, 9)), 0.0, -45.0),
    Landscape("mars", "train", ("mars.png",), 90.0, -90.0),
    Landscape("moon", "train", ("apollo17.png",), 90.0, -90.0),
]

# COCO names the teacher prints → halo's classes (CLASSES order).  The rest
# of COCO is dropped from the labels.
TEACHER_TO_CLASS = {
    "person": "person",
    "bicycle": "bicycle",
    "car": "car",
    "motorcycle": "motorcycle",
    "bus": "bus",
    "truck": "truck",
    "bird": "bird",
}
