# shapo camera intrinsics: pixels, OpenCV convention, pixel centres at integer coordinates
fx: 608.0
fy: 608.0
cx: 423.5
cy: 239.5
width: 848
height: 480
