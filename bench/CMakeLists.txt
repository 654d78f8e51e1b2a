# One folder per stage; each defines its Google Benchmark programs.
add_subdirectory(robot)
add_subdirectory(imaging)
add_subdirectory(lfd)
add_subdirectory(control)
add_subdirectory(sim)
add_subdirectory(ultrasound)
