# One moving joint, read off the two frames of the current pair, in the frame of the input clouds.
#
# name:        the joint's name in the JointState stream
# type:        "revolute" or "prismatic"
# axis:        unit axis (for a prismatic joint, its slide direction); the part turns about it
#              (right hand) or slides along it as the joint's position grows
# pivot:       a point on the axis (revolute: the one nearest the part's centre; prismatic: a
#              point of the part)
# rate:        the motion per unit of the joint that the two frames show when its magnitude is
#              left free (rad per rad, m per m): near 1.0 when the joint's units are what the node
#              was told; near 57.3 or 0.017 when degrees and radians were mixed up
# residual:    the fit's robust loss per point, in point spacings (lower is better; NaN for the
#              model method, which fits nothing)
# part_points: points of the first cloud on the moving part
# part_extent: the moving part's largest extent (m)
# fallback:    the fit failed (too few points move) and this is its initial guess
# parent:      index into the same answer's joints of the joint whose part carries this one (a
#              handle on a door leaf); -1: the static body. The axis and pivot are as they lay in
#              the first frame; the part's motion is its parent's composed with its own
# type_found:  the type was not given (infer_joint_types) and the fit chose it
# type_margin: with type_found, how much worse the other type explained the pair: the log of
#              its fit's loss over this one's (below 0.3 the type is unsure, and ~/status says
#              so); NaN otherwise
string name
string type
geometry_msgs/Vector3 axis
geometry_msgs/Point pivot
float64 rate
float64 residual
uint32 part_points
float64 part_extent
bool fallback
int32 parent
bool type_found
float64 type_margin
