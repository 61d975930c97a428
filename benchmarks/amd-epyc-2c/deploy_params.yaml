# saccade-deploy on AMD EPYC (2 cores), profile sim: configuration A, opencv-dnn ssd, 1 core + planner numpy
# predicted: perception 15.0 Hz (detector alone 20.9 Hz, camera 15 Hz), decisions up to 2066 Hz, 148 MB
# run: saccade-agent --profile sim --params benchmarks/amd-epyc-2c/deploy_params.yaml
/**/yolo_detector:
  ros__parameters:
    backend: ssd
    model_path: ''
    providers: [cpu]
    threads: 1
/**/aif_planner:
  ros__parameters: {backend: numpy}
