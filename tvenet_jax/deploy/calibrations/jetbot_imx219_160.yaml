# Stock Jetbot camera: Sony IMX219 module with a 160-degree (diagonal, full sensor) wide-angle lens
# (Waveshare / Arducam "IMX219-160"), OpenCV fisheye model (cv2.fisheye, equidistant; ROS "equidistant"),
# in the 1280x720 sensor mode that tvenet_jax.deploy.hardware.csi_pipeline() captures.
#
# TYPICAL VALUES, NOT A CALIBRATION OF YOUR UNIT. Source: a public fisheye calibration of one Waveshare
# IMX219-160 module at 1280x720 (a C++ header "camera_calibration.h", 2019, in public code), rounded. Lens
# mounting and focus vary from unit to unit (cx, cy by tens of pixels); calibrate your own camera
# (cv2.fisheye.calibrate, or `ros2 run camera_calibration cameracalibrator --fisheye-...`) and pass that file.
#
# What this model gives (python -c "from tvenet_jax.core.camera import load_calibration as l;
#   print(l('tvenet_jax/deploy/calibrations/jetbot_imx219_160.yaml').fov_deg())"):
#   ~127 deg horizontal, ~69 deg vertical, ~139 deg diagonal field of view over the 1280x720 frame (the
#   16:9 mode crops the sensor, hence less than the lens's 160-deg full-sensor diagonal).
# The CSI pipeline then scales 1280x720 to 224x224 (aspect not kept) and the runtime uses the whole square, so the
# networks see all ~127 x 69 degrees, squeezed horizontally: `--frame-size csi` (the default of
# `python -m tvenet_jax.deploy --backend virtual --camera THIS_FILE`) models exactly that.
#
# Format: ROS camera_info YAML (camera_calibration_parsers), readable by tvenet_jax.core.camera.load_calibration.
image_width: 1280
image_height: 720
camera_name: jetbot_imx219_160
camera_matrix:
  rows: 3
  cols: 3
  data: [603.24, 0.0, 631.04, 0.0, 606.65, 394.51, 0.0, 0.0, 1.0]
distortion_model: equidistant
distortion_coefficients:
  rows: 1
  cols: 4
  data: [-0.0621, 0.1168, -0.2008, 0.1014]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [603.24, 0.0, 631.04, 0.0, 0.0, 606.65, 394.51, 0.0, 0.0, 0.0, 1.0, 0.0]
