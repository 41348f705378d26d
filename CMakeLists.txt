cmake_minimum_required(VERSION 3.16)
project(partmotion)

find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ArticulatedJoint.msg"
  "srv/PredictCloud.srv"
  "srv/GetArticulation.srv"
  DEPENDENCIES builtin_interfaces geometry_msgs sensor_msgs
)

# The two pure-Python packages (the ROS-free library and the node side).
ament_python_install_package(partmotion_core)
ament_python_install_package(partmotion_ros)

# `ros2 run partmotion partmotion_node` (and partmotion_lifecycle_node, the managed one) looks in lib/<package>/.
install(PROGRAMS scripts/partmotion_node scripts/partmotion_lifecycle_node DESTINATION lib/${PROJECT_NAME})
install(DIRECTORY config launch DESTINATION share/${PROJECT_NAME})

ament_export_dependencies(rosidl_default_runtime)
ament_package()
