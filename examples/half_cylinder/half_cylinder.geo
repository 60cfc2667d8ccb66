// A half-cylinder (radius 0.3, length 1, axis along x) lying in a matching groove of a block
// [0,1] x [-0.5,0.5] x [-0.5,0]: a curved contact surface shared by the two bodies
// (conforming, fragmented), P1 tetrahedra.
SetFactory("OpenCASCADE");
r = 0.3;
Box(1) = {0, -0.5, -0.5, 1, 1, 0.5};
Cylinder(2) = {0, 0, 0, 1, 0, 0, r};
Box(3) = {-0.1, -0.6, 0, 1.2, 1.2, 0.5};
BooleanDifference(4) = { Volume{2}; Delete; }{ Volume{3}; Delete; };   // lower half
BooleanFragments{ Volume{1}; Delete; }{ Volume{4}; Delete; }
e = 1e-6;
roller() = Volume In BoundingBox{-e, -r-e, -r-e, 1+e, r+e, e};
block() = Volume{:};
block() -= roller();
curved() = Surface In BoundingBox{-e, -r-e, -r-e, 1+e, r+e, e};  // the roller's surfaces
top() = Surface In BoundingBox{-e, -r-e, -e, 1+e, r+e, e};
end0() = Surface In BoundingBox{-e, -r-e, -r-e, e, r+e, e};
end1() = Surface In BoundingBox{1-e, -r-e, -r-e, 1+e, r+e, e};
curved() -= top();
curved() -= end0();
curved() -= end1();
Physical Volume("block") = {block()};
Physical Volume("roller") = {roller()};
Physical Surface("block_bottom") = Surface In BoundingBox{-e, -0.5-e, -0.5-e, 1+e, 0.5+e, -0.5+e};
Physical Surface("roller_top") = {top()};
Physical Surface("groove") = {curved()};
Mesh.MeshSizeMax = 0.12;
