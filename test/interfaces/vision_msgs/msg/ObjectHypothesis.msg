# One class guess and its confidence.
string class_id
float64 score
