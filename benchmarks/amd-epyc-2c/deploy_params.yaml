# saccade-deploy on AMD EPYC (2 cores), profile sim: configuration A, opencv-dnn ssd, all cores + planner onnx
# predicted: perception 15.0 Hz (detector alone 38.5 Hz, camera 15 Hz, CPU contention 1.00x), decisions up to 2629 Hz, 202 MB
# measured: saccade-agent with this file reached 7.0 Hz in 20 s (1.26 cores busy)
# run: saccade-agent --profile sim --params benchmarks/amd-epyc-2c/deploy_params.yaml
/**/yolo_detector:
  ros__parameters:
    backend: ssd
    model_path: ''
    providers: [cpu]
    threads: 0
/**/aif_planner:
  ros__parameters: {backend: onnx}
