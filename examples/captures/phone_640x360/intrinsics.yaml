# shapo camera intrinsics: pixels, OpenCV convention, pixel centres at integer coordinates
fx: 470.0
fy: 470.0
cx: 319.5
cy: 179.5
width: 640
height: 360
