register_node:
  ros__parameters:
    mode: sequence
