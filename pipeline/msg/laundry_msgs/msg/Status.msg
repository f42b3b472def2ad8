# Outcome of one processing step of an operator, for consumers that need to know why an output is empty.
std_msgs/Header header
string code             # "ok" or a short snake_case reason ("no_hem_elements", "empty_bin", ...)
string detail
