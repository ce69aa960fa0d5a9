"""Several people: grouping detections across views (association); tracking and filtering arrive here."""
