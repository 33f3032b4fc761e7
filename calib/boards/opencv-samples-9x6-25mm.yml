%YAML:1.0
---
# The board of OpenCV's stereo sample pairs (data/calib/opencv-samples): 10x7 squares of 25 mm.
type: chessboard
cols: 9
rows: 6
square_m: 0.025
