# shapo camera intrinsics: pixels, OpenCV convention, pixel centres at integer coordinates
fx: 591.0125
fy: 590.16775
cx: 322.525
cy: 244.11084
width: 640
height: 480
