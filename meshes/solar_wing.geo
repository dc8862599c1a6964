// A solar-array wing as deployed and latched: a yoke and three panels drawn as one surface
// in the plane x3 = 0, joined along the hinge lines x1 = A, A + P, A + 2 P (shared
// curves: one conforming mesh). Clamp it with clamp = "root", the yoke's root edge.
A = 0.8;     // yoke length (x1)
R0 = 0.3;    // yoke width at the root
P = 1.2;     // panel length (x1)
W = 1.0;     // panel width (x2), centred
H = 0.2;     // inset of the yoke's cutout from its edges

// yoke: trapezoid from the root (width R0) to the first hinge (width W), with a
// trapezoidal cutout
Point(1) = {0, -R0/2, 0};  Point(2) = {A, -W/2, 0};  Point(3) = {A, W/2, 0};  Point(4) = {0, R0/2, 0};
Point(5) = {H, -R0/2 * (1 - H/A) - W/2 * H/A + H/2, 0};
Point(6) = {A - H/2, -W/2 + H/2, 0};
Point(7) = {A - H/2, W/2 - H/2, 0};
Point(8) = {H, R0/2 * (1 - H/A) + W/2 * H/A - H/2, 0};
// panels
For k In {1:3}
  Point(10 + k) = {A + k * P, -W/2, 0};
  Point(20 + k) = {A + k * P, W/2, 0};
EndFor

Line(1) = {1, 2};  Line(2) = {2, 3};  Line(3) = {3, 4};  Line(4) = {4, 1};      // yoke
Line(5) = {5, 6};  Line(6) = {6, 7};  Line(7) = {7, 8};  Line(8) = {8, 5};      // cutout
Line(11) = {2, 11};  Line(12) = {11, 21};  Line(13) = {21, 3};                   // panel 1
Line(14) = {11, 12};  Line(15) = {12, 22};  Line(16) = {22, 21};                 // panel 2
Line(17) = {12, 13};  Line(18) = {13, 23};  Line(19) = {23, 22};                 // panel 3

Curve Loop(1) = {1, 2, 3, 4};  Curve Loop(2) = {5, 6, 7, 8};
Plane Surface(1) = {1, 2};                                   // yoke
Curve Loop(3) = {11, 12, 13, -2};   Plane Surface(2) = {3};  // panel 1
Curve Loop(4) = {14, 15, 16, -12};  Plane Surface(3) = {4};  // panel 2
Curve Loop(5) = {17, 18, 19, -15};  Plane Surface(4) = {5};  // panel 3

Physical Curve("root") = {4};        // x1 = 0, held by the spacecraft
Physical Curve("hinge1") = {2};      // yoke - panel 1
Physical Curve("hinge2") = {12};     // panel 1 - panel 2
Physical Curve("hinge3") = {15};     // panel 2 - panel 3
Physical Curve("tip") = {18};
