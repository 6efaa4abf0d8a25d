"""Message and API models shared by the edge and the service. Imports nothing of ours."""
