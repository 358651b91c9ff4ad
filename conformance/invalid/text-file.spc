ply
format ascii 1.0
element vertex 1
end_header
0 0 0
