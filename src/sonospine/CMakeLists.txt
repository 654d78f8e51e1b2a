# One library per pipeline stage; see each folder's README.md.
add_subdirectory(math)
add_subdirectory(robot)
