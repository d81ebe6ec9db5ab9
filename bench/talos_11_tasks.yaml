# Benchmark mission: 11 tasks on the Talos upper body (20 DOF), about 10,000 Euler steps
# when run sequentially. Both arms go through waypoints, grippers open and close.
name: talos-11-tasks
robot:
  model: talos
  locked_joints: [leg_left_1_joint, leg_left_2_joint, leg_left_3_joint, leg_left_4_joint,
                  leg_left_5_joint, leg_left_6_joint, leg_right_1_joint, leg_right_2_joint,
                  leg_right_3_joint, leg_right_4_joint, leg_right_5_joint, leg_right_6_joint]
  initial: {arm_left_4_joint: -0.6, arm_right_4_joint: -0.6}
dt: 0.005
objects:
  - name: table
    shape: {box: [0.6, 1.2, 0.05]}
    pose: {position: [0.65, 0.0, 0.72]}
tasks:
  - {name: open_right, type: joints, joints: [gripper_right_joint], target: [-0.8],
     tolerance: 0.01, gain: {lambda_i: 0.5, lambda_f: 1.0, beta: 2.0}, group: grippers}
  - {name: right_waypoint, type: position, frame: gripper_right_base_link, optional: true,
     target: {position: [0.3, -0.35, 0.85]}, tolerance: 0.02,
     gain: {lambda_i: 0.3, lambda_f: 1.0, beta: 10.0}, group: right arm}
  - {name: right_reach, type: position, frame: gripper_right_base_link,
     target: {position: [0.4, -0.3, 0.9]}, tolerance: 0.005,
     gain: {lambda_i: 0.3, lambda_f: 1.0, beta: 10.0}, group: right arm}
  - {name: close_right, type: joints, joints: [gripper_right_joint], target: [-0.1],
     tolerance: 0.01, gain: {lambda_i: 0.5, lambda_f: 1.0, beta: 2.0}, group: grippers}
  - {name: open_left, type: joints, joints: [gripper_left_joint], target: [-0.8],
     tolerance: 0.01, gain: {lambda_i: 0.5, lambda_f: 1.0, beta: 2.0}, group: grippers}
  - {name: left_waypoint, type: position, frame: gripper_left_base_link, optional: true,
     target: {position: [0.3, 0.35, 0.85]}, tolerance: 0.02,
     gain: {lambda_i: 0.3, lambda_f: 1.0, beta: 10.0}, group: left arm}
  - {name: left_reach, type: position, frame: gripper_left_base_link,
     target: {position: [0.4, 0.35, 0.85]}, tolerance: 0.005,
     gain: {lambda_i: 0.3, lambda_f: 1.0, beta: 10.0}, group: left arm}
  - {name: close_left, type: joints, joints: [gripper_left_joint], target: [-0.1],
     tolerance: 0.01, gain: {lambda_i: 0.5, lambda_f: 1.0, beta: 2.0}, group: grippers}
  - {name: look, type: gaze, frame: rgbd_link, target: {point: [1.5, 0.0, 1.3]},
     tolerance: 0.02, optional: true, gain: {lambda_i: 0.5, lambda_f: 1.0, beta: 2.0},
     group: head}
  - {name: right_back, type: position, frame: gripper_right_base_link,
     target: {position: [0.3, -0.3, 0.8]}, tolerance: 0.01,
     gain: {lambda_i: 0.3, lambda_f: 1.0, beta: 10.0}, group: right arm}
  - {name: left_back, type: position, frame: gripper_left_base_link,
     target: {position: [0.3, 0.3, 0.8]}, tolerance: 0.01,
     gain: {lambda_i: 0.3, lambda_f: 1.0, beta: 10.0}, group: left arm}
relations:
  - {before: open_right, after: right_reach, type: regulated-begin}
  - {before: right_waypoint, after: right_reach, type: end-begin}
  - {before: right_reach, after: close_right, type: regulated-begin}
  - {before: open_left, after: left_reach, type: regulated-begin}
  - {before: left_waypoint, after: left_reach, type: end-begin}
  - {before: left_reach, after: close_left, type: regulated-begin}
  - {before: close_right, after: right_back, type: regulated-begin}
  - {before: close_left, after: left_back, type: regulated-begin}
constraints:
  joint_limits: true
  velocity_limits: true
  collisions:
    - {robot: [arm_left_5_link, arm_left_6_link, arm_left_7_link, gripper_left_base_link],
       object: table, margin: 0.01}
    - {robot: [arm_right_5_link, arm_right_6_link, arm_right_7_link, gripper_right_base_link],
       object: table, margin: 0.01}
