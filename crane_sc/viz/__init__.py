"""Pictures of the crane without ROS: the scene the markers show (scene) and its drawing with matplotlib (render)."""
