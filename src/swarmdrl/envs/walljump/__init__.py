"""The collective wall-jumping task of chapter 3, on MuJoCo."""
