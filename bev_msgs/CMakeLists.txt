cmake_minimum_required(VERSION 3.8)
project(bev_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/DriveSample.msg"
  "msg/PowertrainState.msg"
  "msg/EnergyTotals.msg"
  "msg/SocEstimate.msg"
  "msg/RangeEstimate.msg"
  "msg/CycleStatus.msg"
  "msg/PackTruth.msg"
  "msg/ModelCalibration.msg"
  "msg/RouteSegment.msg"
  "msg/RoutePlan.msg"
  "msg/ArrivalEstimate.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
