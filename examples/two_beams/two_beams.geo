// The two-beam benchmark (paper, Examples 1-4) at level k: each body [0,2]x[0,1]x[0,1]
// ("lower") and [0,2]x[0,1]x[1,2] ("upper") is cut into 2k x k x k cubes, every cube its own
// volume (subdomains = "mesh"), 10 x 10 x 10 Q1 hexahedra per cube; conforming at z = 1.
SetFactory("OpenCASCADE");
k = 1;
n = 10;
For i In {0:2*k-1}
  For j In {0:k-1}
    For l In {0:2*k-1}
      Box(newv) = {i/k, j/k, l/k, 1/k, 1/k, 1/k};
    EndFor
  EndFor
EndFor
Coherence;
e = 1e-6;
Physical Volume("lower") = Volume In BoundingBox{-e, -e, -e, 2+e, 1+e, 1+e};
Physical Volume("upper") = Volume In BoundingBox{-e, -e, 1-e, 2+e, 1+e, 2+e};
Physical Surface("lower_x0") = Surface In BoundingBox{-e, -e, -e, e, 1+e, 1+e};
Physical Surface("upper_x0") = Surface In BoundingBox{-e, -e, 1-e, e, 1+e, 2+e};
Physical Surface("upper_x1") = Surface In BoundingBox{2-e, -e, 1-e, 2+e, 1+e, 2+e};
Physical Surface("upper_top") = Surface In BoundingBox{-e, -e, 2-e, 2+e, 1+e, 2+e};
Physical Surface("contact") = Surface In BoundingBox{-e, -e, 1-e, 2+e, 1+e, 1+e};
Transfinite Curve{:} = n + 1;
Transfinite Surface{:};
Recombine Surface{:};
Transfinite Volume{:};
