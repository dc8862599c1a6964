// A rectangular plate with a circular cutout, drawn as a surface in the plane x3 = 0
// (flexdyn extrudes it by the panel's `thickness`). Clamp it with clamp = "root".
//   0 <= x1 <= L, |x2| <= W/2, minus the disc of radius R about (XC, YC)
L = 1.0;  W = 0.6;  R = 0.15;  XC = 0.6;  YC = 0.0;

Point(1) = {0, -W/2, 0};  Point(2) = {L, -W/2, 0};
Point(3) = {L, W/2, 0};   Point(4) = {0, W/2, 0};
Line(1) = {1, 2};  Line(2) = {2, 3};  Line(3) = {3, 4};  Line(4) = {4, 1};

Point(5) = {XC, YC, 0};
Point(6) = {XC + R, YC, 0};  Point(7) = {XC, YC + R, 0};
Point(8) = {XC - R, YC, 0};  Point(9) = {XC, YC - R, 0};
Circle(5) = {6, 5, 7};  Circle(6) = {7, 5, 8};  Circle(7) = {8, 5, 9};  Circle(8) = {9, 5, 6};

Curve Loop(1) = {1, 2, 3, 4};
Curve Loop(2) = {5, 6, 7, 8};
Plane Surface(1) = {1, 2};

Physical Curve("root") = {4};          // x1 = 0, held by the frame
Physical Curve("tip") = {2};           // x1 = L
Physical Curve("hole") = {5, 6, 7, 8};
