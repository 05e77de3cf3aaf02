"""What the robots and their world are made of, what they sense, and one episode."""
