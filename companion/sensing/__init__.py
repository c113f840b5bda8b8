"""What the UAV senses: camera sources and the image processing on their frames.

``camera_source`` is the one camera interface; its backends (``opencv_capture``,
``picamera2_capture``, ``image_folder``, ``emulator_stream``) are the I/O edge and
are loaded only when ``open_camera`` picks one, so importing this package opens
nothing.
Everything downstream of a source sees ``CameraFrame`` messages only.
"""
