"""The live 3D view (viser): scene arrays, drawing, the GUI panel and a stand-alone demo."""
