// A tapered and swept solid blade (meshed by gmsh in tetrahedra). Clamp it with
// clamp = "root", the face x1 = 0. Sections are rectangles chord x thickness, centred on
// the line x2 = S x1 / L (the sweep), shrinking linearly from the root to the tip.
L = 1.0;                 // span along x1
C0 = 0.20;  C1 = 0.08;   // chord (x2) at the root and the tip
T0 = 0.03;  T1 = 0.012;  // thickness (x3) at the root and the tip
S = 0.25;                // sweep: offset in x2 of the tip section's centre

Point(1) = {0, -C0/2, -T0/2};  Point(2) = {0, C0/2, -T0/2};
Point(3) = {0, C0/2, T0/2};    Point(4) = {0, -C0/2, T0/2};
Point(5) = {L, S - C1/2, -T1/2};  Point(6) = {L, S + C1/2, -T1/2};
Point(7) = {L, S + C1/2, T1/2};   Point(8) = {L, S - C1/2, T1/2};

Line(1) = {1, 2};  Line(2) = {2, 3};  Line(3) = {3, 4};  Line(4) = {4, 1};
Line(5) = {5, 6};  Line(6) = {6, 7};  Line(7) = {7, 8};  Line(8) = {8, 5};
Line(9) = {1, 5};  Line(10) = {2, 6};  Line(11) = {3, 7};  Line(12) = {4, 8};

Curve Loop(1) = {1, 2, 3, 4};        Plane Surface(1) = {1};   // root
Curve Loop(2) = {5, 6, 7, 8};        Plane Surface(2) = {2};   // tip
Curve Loop(3) = {1, 10, -5, -9};     Plane Surface(3) = {3};   // bottom
Curve Loop(4) = {2, 11, -6, -10};    Plane Surface(4) = {4};   // leading edge
Curve Loop(5) = {3, 12, -7, -11};    Plane Surface(5) = {5};   // top
Curve Loop(6) = {4, 9, -8, -12};     Plane Surface(6) = {6};   // trailing edge
Surface Loop(1) = {1, 2, 3, 4, 5, 6};
Volume(1) = {1};

Physical Surface("root") = {1};
Physical Surface("tip") = {2};
Physical Volume("blade") = {1};
