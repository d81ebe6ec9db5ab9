# Talos reaches with both hands; the left hand goes only once its gripper is open.
name: talos-two-hands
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
    pose: {position: [0.65, 0.0, 0.72], rpy: [0, 0, 0]}
    color: [0.55, 0.4, 0.25, 1.0]
tasks:
  - name: open_left_gripper
    type: joints
    joints: [gripper_left_joint]
    target: [-0.9]
    tolerance: 0.01
    gain: {lambda_i: 1.0, lambda_f: 2.0, beta: 5.0}
  - name: reach_left
    type: position
    frame: gripper_left_base_link
    target: {position: [0.4, 0.3, 0.9]}
    tolerance: 0.005
    gain: {lambda_i: 0.5, lambda_f: 3.0, beta: 20.0}
  - name: reach_right
    type: position
    frame: gripper_right_base_link
    target: {position: [0.3, -0.3, 0.8]}
    tolerance: 0.005
    gain: {lambda_i: 0.5, lambda_f: 3.0, beta: 20.0}
  - name: look_ahead
    type: gaze
    frame: rgbd_link
    target: {point: [1.5, 0.0, 1.3]}
    tolerance: 0.02
    optional: true
    gain: {lambda_i: 1.0, lambda_f: 1.0, beta: 1.0}
relations:
  - {before: open_left_gripper, after: reach_left, type: regulated-begin}
constraints:
  joint_limits: true
  velocity_limits: true
  collisions:
    - {robot: [arm_left_5_link, arm_left_6_link, arm_left_7_link, gripper_left_base_link],
       object: table, margin: 0.01}
    - {robot: [arm_right_5_link, arm_right_6_link, arm_right_7_link, gripper_right_base_link],
       object: table, margin: 0.01}
