"""Pure maths shared by both paths: wheel names, SE(2), mecanum kinematics."""
