"""Where observations come from, behind one ``Source`` interface (``base``): the Pixy2 (UART and USB),
an OpenCV camera, a video, an image folder, and a recorded dataset (the dataset format itself, and finding datasets on disk: ``dataset_files``)."""
