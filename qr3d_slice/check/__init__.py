"""`qr3d check`: render the code as a camera above it sees it, and decode it.

* `render`: the scene (the code's height field in its frame, from the
  surface patches or from printed roads) and the ambient-occlusion camera.
* `decode`: OpenCV's QR detectors on the picture, and the verdict.
* `cli`: the command.
"""
