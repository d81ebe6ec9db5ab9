# A small pick for the execution tests: Talos' right hand reaches a can on a table,
# grasps it, and lifts it. dt = 10 ms keeps each run short.
name: pick-can
robot:
  model: talos
  locked_joints: [leg_left_1_joint, leg_left_2_joint, leg_left_3_joint, leg_left_4_joint,
                  leg_left_5_joint, leg_left_6_joint, leg_right_1_joint, leg_right_2_joint,
                  leg_right_3_joint, leg_right_4_joint, leg_right_5_joint, leg_right_6_joint,
                  torso_1_joint, torso_2_joint]
  initial: {arm_left_4_joint: -0.6, arm_right_4_joint: -0.6, gripper_right_joint: -0.05}
dt: 0.01
objects:
  - name: table
    shape: {box: [0.5, 0.8, 0.04]}
    pose: {position: [0.6, 0.0, 0.70]}
  - name: can
    shape: {cylinder: [0.03, 0.12]}
    pose: {position: [0.35, -0.3, 0.85]}
    frames:
      grasp: {position: [0.0, 0.0, 0.02]}
    attach: {frame: gripper_right_base_link, from: close_gripper.regulated}
tasks:
  - name: open_gripper
    type: joints
    joints: [gripper_right_joint]
    target: [-0.9]
    tolerance: 0.01
    gain: {lambda_i: 0.8, lambda_f: 2.0, beta: 5.0}
  - name: reach_can
    type: position
    frame: gripper_right_base_link
    target: {frame: can.grasp}
    tolerance: 0.005
    gain: {lambda_i: 0.6, lambda_f: 3.0, beta: 20.0}
  - name: close_gripper
    type: joints
    joints: [gripper_right_joint]
    target: [-0.3]
    tolerance: 0.01
    gain: {lambda_i: 0.8, lambda_f: 2.0, beta: 5.0}
  - name: lift_can
    type: position
    frame: can
    target: {position: [0.35, -0.3, 0.95]}
    tolerance: 0.005
    gain: {lambda_i: 0.6, lambda_f: 3.0, beta: 20.0}
relations:
  - {before: open_gripper, after: reach_can, type: regulated-begin}
  - {before: reach_can, after: close_gripper, type: regulated-begin}
  - {before: close_gripper, after: lift_can, type: regulated-begin}
constraints:
  joint_limits: true
  velocity_limits: true
  collisions:
    - {robot: [arm_right_5_link, arm_right_6_link, arm_right_7_link, gripper_right_base_link],
       object: table, margin: 0.01}
