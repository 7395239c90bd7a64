# Frames and augmentation of a stream's training (schema: uavfuse.data.datamodule.StreamDataConfig);
# modality, seed, img_size and batch size are set per stream and stage by the study.
root: ${paths.data}/synth/${dataset.synth.name}   # the synthetic preset's folder; set data.root=<path> for real data
num_workers: 2
cache_dir: ${paths.root}/cache/frames
