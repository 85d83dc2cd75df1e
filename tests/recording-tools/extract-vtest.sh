#!/bin/sh
# Test fixture: the first N frames of Debian opencv-doc's vtest.avi (768x576
# pedestrians, BSD-licensed OpenCV sample data) as OUT/cam0/<n>.jpg.
# Needs: apt-get install -y opencv-doc ffmpeg
set -eu
out=$1
n=${2:-10}
src=/usr/share/doc/opencv-doc/examples/data/vtest.avi
[ -f "$src" ] || { echo "missing $src: apt-get install -y opencv-doc" >&2; exit 2; }
command -v ffmpeg >/dev/null || { echo "missing ffmpeg: apt-get install -y ffmpeg" >&2; exit 2; }
mkdir -p "$out/cam0"
ffmpeg -nostdin -v error -i "$src" -frames:v "$n" -q:v 3 "$out/cam0/%d.jpg"
