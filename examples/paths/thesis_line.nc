%
(Li 2014 thesis sec. 3.3.2, Fig. 23: 200 mm straight line along global x, the track,)
(through point A = [1500, 1000, 0] mm, tool rpy [150, 0, -150] deg held, feed 2 mm/s = F120 mm/min)
(A B C are the tool roll, pitch, yaw in degrees, see planner/gcode.py)
G17 G21 G90 G94
G0 X1400 Y1000 Z0 A150 B0 C-150 ; start point (the planner's approach move brings the tool here)
G1 X1600 F120
M30
%
