// A punch [0.3,0.7]^2 x [0.2+g, 0.4+g] pressed into a slab [0,1]^2 x [0,0.2] (m).
// Separate volumes (own nodes) on matching Q1 grids: every node of the punch bottom faces a
// node of the slab top across the gap g.
SetFactory("OpenCASCADE");
g = 1e-5;
h = 0.05;
Rectangle(1) = {0, 0, 0, 1, 1};
Rectangle(2) = {0.3, 0.3, 0.2 + g, 0.4, 0.4};
Transfinite Curve{1:4} = 1 / h + 1;
Transfinite Curve{5:8} = 0.4 / h + 1;
Transfinite Surface{1, 2};
Recombine Surface{1, 2};
slab[] = Extrude{0, 0, 0.2}{ Surface{1}; Layers{0.2 / h}; Recombine; };
punch[] = Extrude{0, 0, 0.2}{ Surface{2}; Layers{0.2 / h}; Recombine; };
Physical Volume("slab") = {slab[1]};
Physical Volume("punch") = {punch[1]};
Physical Surface("slab_bottom") = {1};
Physical Surface("slab_top") = {slab[0]};
Physical Surface("punch_bottom") = {2};
Physical Surface("punch_top") = {punch[0]};
