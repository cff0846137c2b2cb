# slam_gmapping's parameters at their defaults (the values dgmap uses when a key is absent).
# Node parameters (frames, intervals) are used by dgmap_node and accepted by `dgmap run`.
base_frame: base_link
map_frame: map
odom_frame: odom
map_update_interval: 5.0
maxUrange: 0.0          # 0: the laser's max range
sigma: 0.05
kernelSize: 1
lstep: 0.05
astep: 0.05
iterations: 5
lsigma: 0.075
ogain: 3.0
lskip: 0
minimumScore: 0.0
srr: 0.1
srt: 0.2
str: 0.1
stt: 0.2
linearUpdate: 1.0
angularUpdate: 0.5
temporalUpdate: -1.0
resampleThreshold: 0.5
particles: 30
xmin: -100.0
ymin: -100.0
xmax: 100.0
ymax: 100.0
delta: 0.05
llsamplerange: 0.01
llsamplestep: 0.01
lasamplerange: 0.005
lasamplestep: 0.005
throttle_scans: 1
occ_thresh: 0.25
transform_publish_period: 0.05
