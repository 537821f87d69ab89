#!/bin/sh
# How docs/images/meshlab_layers.png and meshlab_thickness.png were made (a one-off, not a CI test).
# Needs: apt-get install -y meshlab x11-apps imagemagick xvfb xdotool; run from the repository root:
#   xvfb-run -a -s '-screen 0 1280x900x24' sh docs/images/meshlab_picture.sh
# The clicks assume MeshLab 2020.09's layout in a 1280x900 window.
set -e
work=/tmp/varoffset_meshlab_picture
mkdir -p "$work"
python -m meshlab_plugin ../shared/meshes/shymel_rpi3b_case_base.stl --project "$work/rpi_case.mlp" \
    --resolution 128 --inner-offset 0.5 --quiet
meshlab "$work/rpi_case.mlp" > "$work/meshlab.log" 2>&1 &
meshlab_pid=$!
sleep 12
window=$(xdotool search --onlyvisible --name "MeshLab" | head -1)
xdotool windowsize "$window" 1280 900 windowmove "$window" 0 0
sleep 3
# tilt the view: drag upwards in the viewer
xdotool mousemove 430 560 mousedown 1 sleep 0.2 mousemove 430 500 sleep 0.2 mousemove 430 440 sleep 0.2 \
    mousemove 440 420 sleep 0.2 mouseup 1
sleep 2
xwd -root -display "$DISPLAY" -silent > "$work/screen.xwd"
convert "$work/screen.xwd" docs/images/meshlab_layers.png
# hide variable_offset and medial_axis (their eye icons) to see the thickness map on the part
xdotool mousemove 898 145 click 1 sleep 1 mousemove 898 207 click 1
sleep 2
xwd -root -display "$DISPLAY" -silent > "$work/screen.xwd"
convert "$work/screen.xwd" -crop 860x695+0+70 +repage docs/images/meshlab_thickness.png
kill "$meshlab_pid"
rm -r "$work"
