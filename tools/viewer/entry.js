// The part of three.js that dresser's report viewer uses, exposed as one global (DRESSER_THREE).
export {
  WebGLRenderer, Scene, PerspectiveCamera, Group, BufferGeometry, BufferAttribute, Mesh, LineSegments, Points,
  MeshStandardMaterial, LineBasicMaterial, PointsMaterial, HemisphereLight, DirectionalLight, AmbientLight, Color,
  Vector3, Box3, DoubleSide, SRGBColorSpace,
} from 'three';
export { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
