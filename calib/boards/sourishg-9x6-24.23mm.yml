%YAML:1.0
---
# The board of the sourishg/stereo-calibration pairs (data/calib/sourishg-set1).
type: chessboard
cols: 9
rows: 6
square_m: 0.02423
