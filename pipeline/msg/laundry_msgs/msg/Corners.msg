# Ground truth of a simulated frame: the cloth's corners as the camera sees them.
std_msgs/Header header
int32[] ids                    # corner ids (sim/README.md: 0 at (u,v)=(0,0), 1 at (1,0), 2 at (1,1), 3 at (0,1))
float64[] x_px                 # projection, column (may lie outside the image)
float64[] y_px                 # projection, row
bool[] visible                 # inside the image and not occluded
